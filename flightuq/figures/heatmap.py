"""Heatmaps of uncertainty fields: lon on x, lat on y (north up), 1 deg of lat drawn 1/cos(lat) times
as tall as 1 deg of lon, so distances look alike in both directions near the field's mid latitude."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import QuadMesh
from matplotlib.figure import Figure

from flightuq.channels import RAW_NAME, WATCHED
from flightuq.episodes.episode import Episode
from flightuq.episodes.fields import UncertaintyField
from flightuq.figures.overlays import draw_scenario, draw_tracks
from flightuq.fileio import atomic_open
from flightuq.scenario import Scenario

# A single map's title (matplotlib's suptitle default is 'large', 12 pt).
TITLE_PT = 12.0

CMAP = "viridis"
DPI = 110
PANEL_WIDTH_IN = 6.0  # per panel, with its colour bar
MAP_HEIGHT_IN = (1.2, 7.0)  # the map's height follows its aspect, within these


def field_panels(field: UncertaintyField, channel: str, scale: str | None) -> list[tuple[np.ndarray, str]]:
    """(map, colour-bar label) per panel: one channel; for "both", the two raw maps side by side, or on a
    normalised `scale` the larger score per cell."""
    if channel not in WATCHED:
        raise ValueError(f"channel {channel!r}: must be one of {', '.join(WATCHED)}")
    shown = scale or "raw"
    if channel == "both" and scale is None:
        return [(field.channel(c), f"{RAW_NAME[c]} {c} ({shown})") for c in ("epistemic", "aleatoric")]
    name = "max(epistemic, aleatoric)" if channel == "both" else f"{RAW_NAME[channel]} {channel}"
    return [(field.channel(channel), f"{name} ({shown})")]


def draw_heatmap(ax: Axes, field: UncertaintyField, values: np.ndarray, vmin: float, vmax: float) -> QuadMesh:
    """The map on `ax` at the field's cell centres, the axes limited to the cells and aspect-corrected."""
    lat, lon = np.asarray(field.lat_deg, np.float64), np.asarray(field.lon_deg, np.float64)
    mesh = ax.pcolormesh(
        lon, lat, values, shading="nearest", cmap=CMAP, vmin=vmin, vmax=vmax, rasterized=True
    )
    ax.set_xlim(*_edges(lon))
    ax.set_ylim(*_edges(lat))
    ax.set_aspect(1.0 / max(math.cos(math.radians(float(np.mean(lat)))), 0.05))
    ax.set_xlabel("longitude (°)")
    ax.set_ylabel("latitude (°)")
    return mesh


def field_figure(
    field: UncertaintyField,
    scenario: Scenario,
    *,
    channel: str,
    episodes: Sequence[Episode] = (),
    title: str = "",
    scale: str | None = None,
) -> Figure:
    """The figure `plot_field` saves (see there)."""
    panels = field_panels(field, channel, scale)
    fig = _figure(1, len(panels), map_height(field), extra_in=1.4)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (values, label) in zip(axes, panels, strict=True):
        vmin, vmax = _range([values])
        mesh = draw_heatmap(ax, field, values, vmin, vmax)
        handles = draw_scenario(ax, scenario) + draw_tracks(ax, episodes)
        fig.colorbar(mesh, ax=ax, label=label, shrink=0.9)
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(len(handles), 3 * len(panels)),
        fontsize="small",
    )
    if title:
        fig.suptitle(fitted(title, fig.get_figwidth(), TITLE_PT), fontsize=TITLE_PT)
    return fig


def fitted(text: str, width_in: float, points: float) -> str:
    """`text` with each line wrapped to what a figure `width_in` wide holds at `points` (a character is
    ~0.55 em on average, 0.6 to spare): a long caption on one panel ran off both edges."""
    chars = max(20, int(width_in * 72 / (0.6 * points)))
    return "\n".join(textwrap.fill(line, chars) if line else line for line in text.split("\n"))


def plot_field(
    field: UncertaintyField,
    scenario: Scenario,
    *,
    channel: str,
    out: Path,
    episodes: Sequence[Episode] = (),
    title: str = "",
    scale: str | None = None,
) -> Path:
    """PNG heatmap of `field`'s `channel` ("epistemic", "aleatoric" or "both") with the scenario's
    detectors (black dots, rings at 1x and 2x range), goal line and start region, and each episode's track
    coloured by controller per segment (policy green, baseline grey-blue, anything else purple). `scale`
    names what the values are (e.g. "minmax", "gamma"; None: raw u) on the colour bar; on a normalised
    scale "both" shows the larger score per cell, raw it shows the two maps side by side. Returns `out`."""
    return save_png(
        field_figure(field, scenario, channel=channel, episodes=episodes, title=title, scale=scale), out
    )


def field_grid_figure(
    fields: Sequence[UncertaintyField] | Sequence[Sequence[UncertaintyField]],
    titles: Sequence[str] | Sequence[Sequence[str]],
    shared_scale: bool = True,
    *,
    scenario: Scenario | None = None,
    channel: str = "epistemic",
    scale: str | None = None,
) -> Figure:
    """The figure `plot_field_grid` saves (see there)."""
    rows, names = _rows(fields), _rows(titles)
    if [len(r) for r in rows] != [len(r) for r in names] or not rows or not rows[0]:
        raise ValueError("plot_field_grid: `titles` must have the shape of `fields` (and not be empty)")
    ncols = max(len(r) for r in rows)
    fig = _figure(len(rows), ncols, max(map_height(f) for row in rows for f in row), extra_in=0.6)
    axes = fig.subplots(len(rows), ncols, squeeze=False)
    maps = [[_single_panel(f, channel, scale) for f in row] for row in rows]
    shared = _range([m for row in maps for m, _ in row])
    mesh = None
    for i, row in enumerate(rows):
        for j in range(ncols):
            ax = axes[i][j]
            if j >= len(row):
                ax.set_visible(False)
                continue
            values, label = maps[i][j]
            vmin, vmax = shared if shared_scale else _range([values])
            mesh = draw_heatmap(ax, row[j], values, vmin, vmax)
            if scenario is not None:
                draw_scenario(ax, scenario)
            ax.set_title(names[i][j], fontsize="medium")
            if not shared_scale:
                fig.colorbar(mesh, ax=ax, label=label, shrink=0.9)
    if shared_scale and mesh is not None:
        fig.colorbar(mesh, ax=axes.ravel().tolist(), label=maps[0][0][1], shrink=0.8)
    return fig


def plot_field_grid(
    fields: Sequence[UncertaintyField] | Sequence[Sequence[UncertaintyField]],
    titles: Sequence[str] | Sequence[Sequence[str]],
    out: Path,
    shared_scale: bool = True,
    *,
    scenario: Scenario | None = None,
    channel: str = "epistemic",
    scale: str | None = None,
) -> Path:
    """PNG grid of heatmap panels, one per field (the paper's Figure 3: rows of agents, columns of training
    steps). `fields` is a list of rows (lists of fields), or one flat list for a single row; `titles` has
    the same shape. `shared_scale`: one colour scale (and bar) for every panel, so panels compare by
    colour; else each panel spans the whole colour map. `channel` and `scale` as in `plot_field` (for
    "both" only on a normalised scale: one map per panel). Returns `out`."""
    return save_png(
        field_grid_figure(fields, titles, shared_scale, scenario=scenario, channel=channel, scale=scale), out
    )


def save_png(fig: Figure, out: str | Path) -> Path:
    """Write `fig` as PNG to `out` atomically (temp file, then rename); creates the parent folder."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out) as f:
        fig.savefig(f, format="png", dpi=DPI)
    return out


def map_height(field: UncertaintyField) -> float:
    """Inches of map height for a panel of `PANEL_WIDTH_IN` that shows `field` at its drawn aspect."""
    (lon0, lon1), (lat0, lat1) = _edges(np.asarray(field.lon_deg)), _edges(np.asarray(field.lat_deg))
    aspect = 1.0 / max(math.cos(math.radians(float(np.mean(field.lat_deg)))), 0.05)
    height = 0.8 * PANEL_WIDTH_IN * (lat1 - lat0) * aspect / max(lon1 - lon0, 1e-9)
    return float(np.clip(height, *MAP_HEIGHT_IN))


def new_figure(width_in: float, height_in: float) -> Figure:
    """A constrained-layout figure on its own Agg canvas: headless, no pyplot, no global backend."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _figure(nrows: int, ncols: int, map_height_in: float, extra_in: float) -> Figure:
    return new_figure(PANEL_WIDTH_IN * ncols, (map_height_in + 0.9) * nrows + extra_in)


def _single_panel(field: UncertaintyField, channel: str, scale: str | None) -> tuple[np.ndarray, str]:
    panels = field_panels(field, channel, scale)
    if len(panels) != 1:
        raise ValueError("plot_field_grid: channel 'both' needs a normalised `scale` (one map per panel)")
    return panels[0]


def _range(maps: Sequence[np.ndarray]) -> tuple[float, float]:
    """(min, max) over the finite values of `maps`; a constant or empty map gets a unit-wide range."""
    finite = [np.asarray(m, np.float64)[np.isfinite(m)] for m in maps]
    values = np.concatenate(finite) if finite else np.zeros(0)
    if values.size == 0:
        return 0.0, 1.0
    lo, hi = float(values.min()), float(values.max())
    return (lo, hi) if hi > lo else (lo - 0.5, lo + 0.5)


def _edges(centres: np.ndarray) -> tuple[float, float]:
    half = 0.5 * (centres[1] - centres[0]) if len(centres) > 1 else 0.5
    half2 = 0.5 * (centres[-1] - centres[-2]) if len(centres) > 1 else 0.5
    return float(centres[0] - half), float(centres[-1] + half2)


def _rows(items: Sequence) -> list[list]:
    """A flat list as one row, a list of lists as rows."""
    if items and isinstance(items[0], UncertaintyField | str):
        return [list(items)]
    return [list(row) for row in items]
