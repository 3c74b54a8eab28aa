"""The study's figures as PNG (matplotlib, Agg): Figure 1 (batch u_e and lambda_e against steps, mean and
range over seeds, with the level finding 1's fall times are read at), Figure 3 (u_e fields at the snapshot
steps for Agent+0 and Agent-3 on one logarithmic colour scale clipped to robust percentiles, and beside
each row the map of its reduction between the first two snapshots), Figure 2 (the aleatoric field, min-max
normalised, behind a monitored flight coloured by controller), and the extended grid's u_e and mean Q.
Every figure states n (seeds, or flights) in a title or legend. Each function returns the file and the
arrays it drew, and `axes`: each panel's title, legend labels and how many artists it drew, so a caller (a
test) can check the figure shows the data it was given."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.fileio import atomic_open
from flightuq.study.data import FieldSnapshot, RunData, StudyData
from flightuq.study.findings import agent_label, smooth

# The paper's Figure 1 colours: Agent+0 red, Agent-2 black, Agent-3 green, Agent-4 blue.
PAPER_COLOURS = {0.0: "tab:red", 1e-2: "black", 1e-3: "tab:green", 1e-4: "tab:blue"}
DPI = 110


@dataclass
class Drawn:
    path: Path
    data: dict[str, Any] = field(default_factory=dict)


def pyplot() -> Any:
    """matplotlib's pyplot on the headless Agg backend, imported only when a study draws."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def describe_axes(fig: Any) -> list[dict[str, Any]]:
    """Per panel of `fig` (colour bars left out): its title, legend labels and the count of artists holding
    data (lines with points, filled areas and meshes, images)."""
    found = []
    for ax in fig.get_axes():
        if ax.get_label() == "<colorbar>":
            continue
        legend = ax.get_legend()
        lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
        found.append(
            {
                "title": ax.get_title(),
                "suptitle": fig._suptitle.get_text() if fig._suptitle is not None else "",
                "legend": [t.get_text() for t in legend.get_texts()] if legend is not None else [],
                "artists": len(lines) + len(ax.collections) + len(ax.images),
            }
        )
    return found


def save_figure(fig: Any, out: Path) -> Path:
    """Write `fig` as PNG to `out` atomically and close it (pyplot keeps every open figure)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out) as f:
        fig.savefig(f, format="png", dpi=DPI, bbox_inches="tight")
    pyplot().close(fig)
    return out


def seed_band(runs: Sequence[RunData], metric: str, smoothed: bool) -> tuple[np.ndarray, ...] | None:
    """(steps, mean, low, high) of a metric over runs on the union of their steps (each run interpolated
    within its own range only), or None without records."""
    curves = []
    for run in runs:
        s, v = run.series(metric)
        if len(s):
            curves.append((s, smooth(v) if smoothed else v))
    if not curves:
        return None
    steps = np.unique(np.concatenate([s for s, _ in curves]))
    stack = np.full((len(curves), len(steps)), np.nan)
    for i, (s, v) in enumerate(curves):
        inside = (steps >= s[0]) & (steps <= s[-1])
        stack[i, inside] = np.interp(steps[inside], s, v)
    return steps, np.nanmean(stack, axis=0), np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)


def figure_1(study: StudyData, out: Path) -> Drawn:
    """Batch u_e (smoothed) per agent, mean and range over seeds; the dashed level is half the highest
    smoothed peak (mean over seeds of each seed's), and a dot marks each agent's median fall time there:
    finding 1's "decays faster" is the dot further left (`findings.fall_time`)."""
    from flightuq.study.findings import common_level, fall_time

    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, height_ratios=(2, 1))
    drawn: dict[str, Any] = {}
    agents = study.agents()
    levels = {seed: common_level([a[seed] for a in agents.values() if seed in a]) for seed in study.seeds()}
    shown_levels = [v for v in levels.values() if v is not None]
    if shown_levels:
        level = float(np.mean(shown_levels))
        top.axhline(level, color="grey", ls="--", lw=0.8, label="half the highest peak (fall-time level)")
        drawn["level"] = level
    for lam, by_seed in agents.items():
        colour = PAPER_COLOURS.get(lam)
        label = f"{agent_label(lam)} (n = {len(by_seed)} seed{'s' if len(by_seed) > 1 else ''})"
        band = seed_band(list(by_seed.values()), "u_e", smoothed=True)
        if band is not None:
            steps, mean, low, high = band
            top.plot(steps, mean, color=colour, label=label, lw=1.5)
            top.fill_between(steps, low, high, color=colour, alpha=0.2, lw=0)
            drawn[f"u_e {lam:g}"] = band
        falls = [
            f[0]
            for seed, run in by_seed.items()
            if levels.get(seed) is not None and (f := fall_time(run, levels[seed])) is not None
        ]
        if falls and shown_levels:
            top.plot([float(np.median(falls))], [drawn["level"]], "o", color=colour, ms=6, mec="black")
            drawn[f"fall {lam:g}"] = float(np.median(falls))
        lam_band = seed_band(list(by_seed.values()), "lambda_e", smoothed=False)
        if lam_band is not None and lam > 0:  # Agent+0's weight is 0 throughout (said in the label)
            bottom.plot(lam_band[0], lam_band[1], color=colour, label=agent_label(lam))
            drawn[f"lambda_e {lam:g}"] = lam_band
    top.set_yscale("log")
    top.set_ylabel("batch u_e (smoothed)")
    n = len(study.seeds())
    top.set_title(
        f"Figure 1: batch epistemic uncertainty, mean and range over n = {n} seed{'s' if n != 1 else ''}\n"
        "dot: median step after which the curve stays below the dashed level (finding 1's fall time)",
        fontsize=9,
    )
    top.legend(fontsize=8)
    bottom.set_ylabel("lambda_e (Agent+0: 0)")
    bottom.set_xlabel("environment steps")
    if any(lam > 0 for lam in agents):
        bottom.set_yscale("log")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    drawn["axes"] = describe_axes(fig)
    return Drawn(save_figure(fig, out), drawn)


def _field(snap: FieldSnapshot, u_e: np.ndarray | None = None, u_a: np.ndarray | None = None) -> Any:
    from flightuq.episodes.fields import UncertaintyField

    chosen_e = snap.u_e if u_e is None else u_e
    chosen_a = snap.u_a if u_a is None else u_a
    return UncertaintyField(snap.lat_deg, snap.lon_deg, np.zeros(0), chosen_e, chosen_a)


def _scenario(run: RunData) -> Any:
    from flightuq.run_files import parse_run_scenario
    from flightuq.scenario import load_scenario

    if run.scenario is not None:
        return parse_run_scenario(run.scenario, run.key)
    return load_scenario(run.config.get("scenario", "paper"))


def figure_3(study: StudyData, out: Path, lambdas: tuple[float, float] = (0.0, 1e-3)) -> Drawn:
    """The two agents' u_e fields at the snapshot steps of the lowest seed that has both, one row each, on
    one logarithmic colour scale clipped to the 2nd-98th percentiles of every panel's values (a linear scale
    up to the detector's peak shows the rest as one colour); beside each row, the reduction
    u_e(first) - u_e(second) on a symmetric diverging scale (where the drop concentrates: finding 3). A
    missing snapshot leaves its panel blank."""
    from matplotlib.colors import LogNorm, TwoSlopeNorm

    from flightuq.figures.overlays import draw_scenario

    agents = study.agents()
    seeds = sorted(set(agents.get(lambdas[0], {})) & set(agents.get(lambdas[1], {})))
    drawn: dict[str, Any] = {"seed": seeds[0] if seeds else None}
    rows: list[tuple[float, list[tuple[int, FieldSnapshot | None]]]] = []
    for lam in lambdas:
        run = agents.get(lam, {}).get(drawn["seed"])
        if run is None:
            continue
        snaps = [(step, run.snapshot(step)) for step in study.field_steps]
        if any(snap is not None for _, snap in snaps):
            rows.append((lam, snaps))
            drawn.update({f"{lam:g}@{step}": snap.u_e for step, snap in snaps if snap is not None})
    if not rows:
        return Drawn(_placeholder(out, "Figure 3: no field snapshots of Agent+0 and Agent-3"), drawn)
    values = np.concatenate(
        [snap.u_e[np.isfinite(snap.u_e) & (snap.u_e > 0)] for _, snaps in rows for _, snap in snaps if snap]
    )
    low, high = np.percentile(values, [2, 98]) if values.size else (1e-6, 1.0)
    low, high = float(low), float(max(high, low * 1.01))
    drops = {}
    for lam, snaps in rows:
        a, b = snaps[0][1], snaps[1][1] if len(snaps) > 1 else None
        if a is not None and b is not None and a.u_e.shape == b.u_e.shape:
            drops[lam] = a.u_e - b.u_e
    span = max((float(np.nanpercentile(np.abs(d), 98)) for d in drops.values()), default=1.0) or 1.0
    scenario = _scenario(agents[rows[0][0]][drawn["seed"]])
    plt = pyplot()
    ncols = len(study.field_steps) + 1
    fig, axes = plt.subplots(
        len(rows), ncols, figsize=(3.1 * ncols, 2.9 * len(rows)), squeeze=False, layout="constrained"
    )
    mesh = diff = None
    for (lam, snaps), row in zip(rows, axes, strict=True):
        for ax, (step, snap) in zip(row[:-1], snaps, strict=True):
            if snap is None:
                ax.set_title(f"{agent_label(lam)}, step {step:,}: no snapshot", fontsize=8)
                ax.set_axis_off()
                continue
            shown = np.where(snap.u_e > 0, snap.u_e, np.nan)
            norm = LogNorm(vmin=low, vmax=high, clip=True)
            mesh = ax.pcolormesh(
                snap.lon_deg, snap.lat_deg, shown, norm=norm, cmap="viridis", shading="nearest"
            )
            draw_scenario(ax, scenario)
            ax.set_title(f"{agent_label(lam)}, step {snap.step:,}", fontsize=8)
        ax = row[-1]
        if lam in drops:
            first, second = snaps[0][1], snaps[1][1]
            diff = ax.pcolormesh(
                first.lon_deg,
                first.lat_deg,
                drops[lam],
                norm=TwoSlopeNorm(vcenter=0.0, vmin=-span, vmax=span),
                cmap="RdBu_r",
                shading="nearest",
            )
            draw_scenario(ax, scenario)
            ax.set_title(f"{agent_label(lam)}: reduction {first.step:,} → {second.step:,}", fontsize=8)
            drawn[f"drop {lam:g}"] = drops[lam]
        else:
            ax.set_title(f"{agent_label(lam)}: no reduction map (a snapshot is missing)", fontsize=8)
            ax.set_axis_off()
        for a in row:
            a.tick_params(labelsize=7)
    if mesh is not None:
        fig.colorbar(
            mesh, ax=axes[:, :-1].ravel().tolist(), shrink=0.8, label="u_e (log, 2nd-98th percentile)"
        )
    if diff is not None:
        fig.colorbar(diff, ax=axes[:, -1].tolist(), shrink=0.8, label="u_e reduction (red: fell)")
    n = len(seeds)
    fig.suptitle(
        f"Figure 3: u_e fields of seed {drawn['seed']} (one of n = {n} seed{'s' if n != 1 else ''} with both "
        "agents) and where u_e fell between the first two snapshots",
        fontsize=9,
    )
    drawn["axes"] = describe_axes(fig)
    drawn["scale"] = (low, high)
    return Drawn(save_figure(fig, out), drawn)


def figure_2(
    snap: FieldSnapshot | None, run: RunData, episodes: Sequence[Any], out: Path, title: str
) -> Drawn:
    """The aleatoric field, min-max normalised over the field (the monitor's scale in the paper), with the
    flights' tracks coloured by controller (`flightuq.figures.plot_field`)."""
    from flightuq.episodes.fields import minmax
    from flightuq.figures import plot_field

    if snap is None:
        return Drawn(_placeholder(out, f"{title}: no aleatoric field"), {})
    scaled = minmax(snap.u_a)
    path = plot_field(
        _field(snap, u_a=scaled),
        _scenario(run),
        channel="aleatoric",
        out=out,
        episodes=episodes,
        title=title,
        scale="minmax",
    )
    return Drawn(path, {"u_a": scaled, "tracks": [(e.lon_deg, e.lat_deg, e.controller) for e in episodes]})


def _placeholder(out: Path, text: str) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 2))
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    ax.set_axis_off()
    return save_figure(fig, out)


def figure_extended(runs: Sequence[RunData], out: Path) -> Drawn:
    """Batch u_e and mean Q of every run outside the paper's four agents: where the critics run away."""
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    drawn: dict[str, Any] = {}
    colours = plt.get_cmap("plasma")
    lambdas = sorted({r.lambda_e for r in runs})
    seeds = sorted({r.seed for r in runs})
    for run in runs:
        colour = np.asarray(colours(lambdas.index(run.lambda_e) / max(1, len(lambdas) - 1) * 0.85)[:3])
        # Seeds of one configuration in lighter shades of its colour, so each line can be told apart.
        colour = colour + (1 - colour) * 0.6 * seeds.index(run.seed) / max(1, len(seeds))
        style = "-" if run.target_rule == "pair_min" else "--"
        label = f"lambda_e={run.lambda_e:g} {run.schedule} {run.target_rule} s{run.seed}"
        for ax, metric in ((top, "u_e"), (bottom, "q_mean")):
            s, v = run.series(metric)
            if len(s):
                ax.plot(s, v, style, color=colour, label=label if metric == "u_e" else None, lw=1.2)
                drawn[f"{run.key} {metric}"] = (s, v)
    top.set_yscale("log")
    top.set_ylabel("batch u_e")
    bottom.set_yscale("symlog", linthresh=100.0)
    bottom.set_ylabel("batch mean Q")
    bottom.set_xlabel("environment steps")
    top.set_title(
        f"Extended grid: n = {len(runs)} runs, a line each (lighter: a later seed)\n"
        "solid pair_min, dashed other target rules"
    )
    if runs:
        top.legend(fontsize=6, ncol=2)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    drawn["axes"] = describe_axes(fig)
    return Drawn(save_figure(fig, out), drawn)


def has_series(runs: Sequence[RunData]) -> bool:
    """Whether any of `runs` logged batch u_e or mean Q: the extended figure is drawn only then (else its
    axes would be empty)."""
    return any(len(r.series(m)[0]) for r in runs for m in ("u_e", "q_mean"))
