"""Divergence between backends against decisions: one line per comparison case (the median over
episodes) with its interquartile band, drawn from a `compare` report alone (compare.json)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from flightuq.figures.heatmap import new_figure, save_png

CASE_COLORS = {
    "open_loop": "#1f77b4",
    "closed_loop": "#2ca02c",
    "still_air_open_loop": "#d62728",
    "still_air_closed_loop": "#ff7f0e",
}


def divergence_figure(report: dict[str, Any]) -> Figure:
    """The figure `plot_divergence` saves (see there)."""
    fig = new_figure(8.0, 4.8)
    ax = fig.subplots()
    for name, title in report["cases"].items():
        series = report[name]["position_divergence_m"]
        decisions = np.arange(len(series["median"]))
        # Log scale: divergence grows from metres to kilometres; the start (0 m by construction) is left out.
        shown = decisions >= 1
        color = CASE_COLORS.get(name, "black")
        ax.fill_between(
            decisions[shown],
            np.asarray(series["p25"])[shown],
            np.asarray(series["p75"])[shown],
            color=color,
            alpha=0.2,
            lw=0,
        )
        style = "--" if "closed_loop" in name else "-"  # the still-air cases overlap: tell them apart
        ax.plot(
            decisions[shown], np.asarray(series["median"])[shown], style, color=color, lw=1.8, label=title
        )
    ax.set_yscale("log")
    ax.set_xlabel("decision")
    ax.set_ylabel("position divergence (m)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small", title="median over episodes, band: 25-75 %", title_fontsize="small")
    ax.set_title(
        f"{report['scenario']} ({report['weather']}), {report['controller']}, {report['episodes']} episodes",
        fontsize="medium",
    )
    return fig


def plot_divergence(report: dict[str, Any], out: str | Path) -> Path:
    """PNG of position divergence (m, log scale) against decisions for every case of a `compare` report:
    the median over episodes as a line, the 25-75 % band shaded. Returns `out`."""
    return save_png(divergence_figure(report), out)
