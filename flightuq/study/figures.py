"""The study's figures as PNG (matplotlib, Agg): Figure 1 (batch u_e and lambda_e against steps, mean and
range over seeds), Figure 3 (u_e fields at the snapshot steps for Agent+0 and Agent-3 on one colour scale),
Figure 2 (the aleatoric field, min-max normalised, behind a monitored flight coloured by controller), and
the extended grid's u_e and mean Q. The field figures are drawn by `flightuq.figures`. Each function returns the file and the arrays it drew, so a caller (a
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
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, height_ratios=(2, 1))
    drawn: dict[str, Any] = {}
    for lam, by_seed in study.agents().items():
        colour = PAPER_COLOURS.get(lam)
        label = f"{agent_label(lam)} ({len(by_seed)} seed{'s' if len(by_seed) > 1 else ''})"
        band = seed_band(list(by_seed.values()), "u_e", smoothed=True)
        if band is not None:
            steps, mean, low, high = band
            top.plot(steps, mean, color=colour, label=label, lw=1.5)
            top.fill_between(steps, low, high, color=colour, alpha=0.2, lw=0)
            drawn[f"u_e {lam:g}"] = band
        lam_band = seed_band(list(by_seed.values()), "lambda_e", smoothed=False)
        if lam_band is not None and lam > 0:  # Agent+0's weight is 0 throughout (said in the label)
            bottom.plot(lam_band[0], lam_band[1], color=colour, label=agent_label(lam))
            drawn[f"lambda_e {lam:g}"] = lam_band
    top.set_yscale("log")
    top.set_ylabel("batch u_e (smoothed)")
    top.set_title(
        "Figure 1: batch epistemic uncertainty (mean, band = range over seeds) and epistemic weight"
    )
    top.legend(fontsize=8)
    bottom.set_ylabel("lambda_e (Agent+0: 0)")
    bottom.set_xlabel("environment steps")
    if any(lam > 0 for lam in study.agents()):
        bottom.set_yscale("log")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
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
    """The two agents' u_e fields at the snapshot steps on one colour scale (`flightuq.figures`), for the
    lowest seed that has both agents; a missing snapshot leaves its panel out of the row."""
    from flightuq.figures import plot_field_grid

    agents = study.agents()
    seeds = sorted(set(agents.get(lambdas[0], {})) & set(agents.get(lambdas[1], {})))
    drawn: dict[str, Any] = {"seed": seeds[0] if seeds else None}
    rows, titles = [], []
    for lam in lambdas:
        run = agents.get(lam, {}).get(drawn["seed"])
        snaps = [(step, run.snapshot(step)) for step in study.field_steps] if run is not None else []
        shown = [(step, snap) for step, snap in snaps if snap is not None]
        if shown:
            rows.append([_field(snap) for _, snap in shown])
            titles.append([f"{agent_label(lam)}, step {snap.step:,}" for _, snap in shown])
            drawn.update({f"{lam:g}@{step}": snap.u_e for step, snap in shown})
    if not rows:
        return Drawn(_placeholder(out, "Figure 3: no field snapshots of Agent+0 and Agent-3"), drawn)
    scenario = _scenario(agents[lambdas[0]][drawn["seed"]])
    return Drawn(plot_field_grid(rows, titles, out, shared_scale=True, scenario=scenario), drawn)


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
    for run in runs:
        colour = colours(lambdas.index(run.lambda_e) / max(1, len(lambdas) - 1) * 0.85)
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
    top.set_title("Extended grid: solid pair_min, dashed other target rules")
    if runs:
        top.legend(fontsize=6, ncol=2)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return Drawn(save_figure(fig, out), drawn)
