"""The exploration study's figures as PNG (matplotlib, Agg), drawn from `flightuq.study.exploration`'s
measures only:

    success    evaluation success against env steps, one panel per goal distance (columns) and target rule
               (rows): per lambda_e the median over seeds at each nominal evaluation step with the band
               between their quartiles, a cross where a run was stopped as a runaway
    coverage   the states of the replay buffer per 0.05 deg cell, lambda_e = 0 beside the best lambda_e, at the
               same step, one row per goal distance
    steps      steps to 90 % success against the goal distance, per lambda_e, each seed a point; a seed that
               never reached it is an open triangle at the budget
Each function returns the file and the arrays it drew, so a test can check a figure shows its data.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.study.exploration import SUCCESS_TARGET, RunMeasures
from flightuq.study.figures import describe_axes, pyplot, save_figure

LAMBDA_COLOURS = {0.0: "black", 1.0: "tab:blue", 10.0: "tab:orange"}
_MORE_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown")
# The success figure's band: the quartiles over seeds. With eight seeds a min-max band is two outliers'
# envelope, and six of them overlapping hid every line.
BAND = (0.25, 0.75)


@dataclass
class Drawn:
    path: Path
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CoverageMap:
    """One panel of the coverage figure: buffer states per cell over the study's grid."""

    distance_deg: float
    label: str  # e.g. "lambda_e = 10, pair_min, seed 0"
    step: int  # transitions the map holds (the first `step` of the buffer)
    counts: np.ndarray  # (n_lat, n_lon)
    lat_edges: np.ndarray
    lon_edges: np.ndarray
    coverage: float
    goal_lon_deg: float
    start: tuple[float, float]  # (lat, lon)
    detector: tuple[float, float, float]  # (lat, lon, range in m)


def lambda_colour(lam: float, all_lambdas: Sequence[float]) -> str:
    if lam in LAMBDA_COLOURS:
        return LAMBDA_COLOURS[lam]
    others = sorted(x for x in all_lambdas if x not in LAMBDA_COLOURS)
    return _MORE_COLOURS[others.index(lam) % len(_MORE_COLOURS)]


def success_band(
    runs: Sequence[RunMeasures], band: tuple[float, float] = BAND
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(steps, median, low, high) of evaluation success over runs at each nominal evaluation step, low and
    high the `band` quantiles (the measures hold the step each evaluation was due at, the same for every
    seed, so the median at an x is over the seeds, not one seed's value beside another's); a run counts at
    the steps it reached (a run stopped early drops out of the later steps)."""
    steps = np.unique(np.concatenate([np.asarray(r.eval_steps, dtype=float) for r in runs] or [np.zeros(0)]))
    stack = np.full((len(runs), len(steps)), np.nan)
    for i, r in enumerate(runs):
        index = np.searchsorted(steps, np.asarray(r.eval_steps, dtype=float))
        stack[i, index] = r.eval_success
    if not len(steps):
        return steps, steps, steps, steps
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a step no run reached: NaN, not drawn
        low, high = np.nanquantile(stack, band, axis=0)
        return steps, np.nanmedian(stack, 0), low, high


def success_figure(measures: Sequence[RunMeasures], out: Path) -> Drawn:
    plt = pyplot()
    distances = sorted({m.distance_deg for m in measures})
    lambdas = sorted({m.lambda_e for m in measures})
    rules = sorted({m.rule for m in measures}, key=lambda r: (r != "pair_min", r))
    cols, rows = max(1, len(distances)), max(1, len(rules))
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(max(7.0, 4.6 * cols), 0.6 + 3.4 * rows),
        sharex=True,
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    drawn: dict[str, Any] = {}
    for row, rule in zip(axes, rules, strict=False):
        for ax, d in zip(row, distances, strict=False):
            for lam in lambdas:
                runs = [m for m in measures if m.distance_deg == d and m.lambda_e == lam and m.rule == rule]
                if not runs:
                    continue
                steps, median, low, high = success_band(runs)
                colour = lambda_colour(lam, lambdas)
                ax.plot(steps, median, color=colour, label=f"λe={lam:g} (n={len(runs)})", lw=1.6)
                if len(runs) > 1:
                    ax.fill_between(steps, low, high, color=colour, alpha=0.15, lw=0)
                for r in runs:
                    if r.runaway and r.eval_steps:
                        ax.plot(r.eval_steps[-1], r.eval_success[-1], "x", color=colour, ms=8, mew=2)
                drawn[f"{d:g}/{lam:g}/{rule}"] = (steps, median)
            ax.axhline(SUCCESS_TARGET, color="grey", lw=0.8, ls=":")
            ax.set_title(f"goal {d:g}° west, {rule}", fontsize=10)
            ax.set_ylim(-0.03, 1.03)
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:  # the target line has no label
                ax.legend(fontsize=7, loc="upper left")
        row[0].set_ylabel("evaluation success")
    for ax in axes[-1]:
        ax.set_xlabel("env steps")
    seeds = len({m.seed for m in measures})
    episodes = sorted({m.eval_episodes for m in measures if m.eval_episodes})
    fig.suptitle(
        "Success against steps per λe (sparse reward): median over seeds at each evaluation step, band "
        "between their quartiles\n"
        f"(n seeds per line in the legend, {seeds} seeds in all; "
        f"{'/'.join(map(str, episodes)) or '?'} episodes per evaluation; x: stopped as a runaway; "
        "dotted: the 90 % target)",
        fontsize=9,
    )
    drawn["axes"] = describe_axes(fig)
    return Drawn(save_figure(fig, out), drawn)


def coverage_figure(maps: Sequence[CoverageMap], out: Path) -> Drawn:
    """Rows of maps, two per goal distance (lambda_e = 0 first), one colour scale per row, every panel over
    the same lon/lat range (the widest grid's), the panel's own grid outlined."""
    plt = pyplot()
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Circle, Rectangle

    distances = sorted({m.distance_deg for m in maps})
    rows = [[m for m in maps if m.distance_deg == d] for d in distances]
    ncols = max((len(r) for r in rows), default=1)
    lon_lo = min((float(m.lon_edges[0]) for m in maps), default=0.0)
    lon_hi = max((float(m.lon_edges[-1]) for m in maps), default=1.0)
    lat_lo = min((float(m.lat_edges[0]) for m in maps), default=0.0)
    lat_hi = max((float(m.lat_edges[-1]) for m in maps), default=1.0)
    aspect = (lat_hi - lat_lo) / max(lon_hi - lon_lo, 1e-9)
    fig, axes = plt.subplots(
        max(1, len(rows)),
        ncols,
        figsize=(4.4 * ncols, 0.4 + 4.4 * min(aspect, 2.0) * max(1, len(rows)) * 0.85),
        squeeze=False,
        layout="constrained",
    )
    for row, panels in zip(axes, rows, strict=False):
        top = max(float(p.counts.max()) for p in panels) or 1.0
        mesh = None
        for ax, p in zip(row, panels, strict=False):
            shown = np.where(p.counts > 0, p.counts, np.nan)
            mesh = ax.pcolormesh(
                p.lon_edges, p.lat_edges, shown, norm=LogNorm(vmin=1, vmax=max(top, 2.0)), cmap="viridis"
            )
            box = (p.lon_edges[0], p.lat_edges[0])
            width, height = p.lon_edges[-1] - p.lon_edges[0], p.lat_edges[-1] - p.lat_edges[0]
            ax.add_patch(Rectangle(box, width, height, fill=False, ls="--", lw=0.6, color="grey"))
            ax.axvline(p.goal_lon_deg, color="tab:green", lw=1.2)
            lat, lon, range_m = p.detector
            ax.add_patch(Circle((lon, lat), 2 * range_m / 111_320, fill=False, color="tab:red", lw=1.0))
            ax.plot(p.start[1], p.start[0], "w*", ms=9, mec="black")
            ax.set_xlim(lon_lo, lon_hi)  # as a map: west on the left
            ax.set_ylim(lat_lo, lat_hi)
            ax.set_aspect("equal")
            ax.set_title(f"{p.label}\nstep {p.step:,}: {100 * p.coverage:.1f} % of cells visited", fontsize=8)
            ax.set_xlabel("lon (deg)", fontsize=8)
            ax.set_ylabel("lat (deg)", fontsize=8)
        for ax in row[len(panels) :]:
            ax.axis("off")
        if mesh is not None:
            fig.colorbar(mesh, ax=list(row), shrink=0.8, label="buffer states per cell")
    fig.suptitle(
        "Replay-buffer coverage (green: goal line; red: detector, 2 ranges; star: start; dashed: the grid)",
        fontsize=9,
    )
    return Drawn(save_figure(fig, out), {f"{m.distance_deg:g}/{m.label}": m.counts for m in maps})


def steps_figure(measures: Sequence[RunMeasures], out: Path) -> Drawn:
    """Steps to 90 % against goal distance, one panel per rule; lambda_e side by side at each distance."""
    plt = pyplot()
    rules = sorted({m.rule for m in measures}, key=lambda r: (r != "pair_min", r))
    lambdas = sorted({m.lambda_e for m in measures})
    distances = sorted({m.distance_deg for m in measures})
    fig, axes = plt.subplots(
        1,
        max(1, len(rules)),
        figsize=(5.0 * max(1, len(rules)), 4.0),
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    drawn: dict[str, Any] = {}
    group = 0.8 / max(1, len(lambdas))  # each lambda_e's share of a distance's slot, its seeds spread inside
    for ax, rule in zip(axes[0], rules, strict=False):
        budget = max((m.budget for m in measures if m.rule == rule), default=1)
        for j, lam in enumerate(lambdas):
            colour = lambda_colour(lam, lambdas)
            xs, ys, cx, cy = [], [], [], []
            for i, d in enumerate(distances):
                runs = [m for m in measures if m.rule == rule and m.lambda_e == lam and m.distance_deg == d]
                spread = 0.8 * group / max(1, len(runs))
                for k, r in enumerate(sorted(runs, key=lambda m: m.seed)):
                    x = i + (j - (len(lambdas) - 1) / 2) * group + (k - (len(runs) - 1) / 2) * spread
                    if r.to_target is None:
                        cx.append(x)
                        cy.append(r.budget)
                    else:
                        xs.append(x)
                        ys.append(r.to_target)
            ax.plot(xs, ys, "o", color=colour, label=f"λe={lam:g}")
            ax.plot(cx, cy, "^", color=colour, mfc="none", ms=6)
            drawn[f"{rule}/{lam:g}"] = {"reached": (xs, ys), "censored": (cx, cy)}
        ax.axhline(budget, color="grey", lw=0.8, ls=":")
        ax.set_xticks(range(len(distances)), [f"{d:g}°" for d in distances])
        ax.set_xlim(-0.5, len(distances) - 0.5)
        ax.set_xlabel("goal distance west of the start")
        ax.set_ylim(0, budget * 1.08)
        n = len({m.seed for m in measures if m.rule == rule})
        ax.set_title(f"target rule {rule}, n = {n} seeds", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    axes[0][0].set_ylabel("env steps to 90 % success")
    fig.suptitle(
        "Steps to 90 % success (two evaluations in a row), each seed a point; open ▲: not reached by the budget",
        fontsize=9,
    )
    drawn["axes"] = describe_axes(fig)
    return Drawn(save_figure(fig, out), drawn)
