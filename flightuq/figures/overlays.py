"""What is drawn over a heatmap: detectors with range rings, the goal line, the start region, the weather
(turbulence zones by severity, the wind as an arrow from the start), tracks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from flightuq.dynamics.weather import severity_name
from flightuq.episodes.episode import Episode
from flightuq.episodes.wind import ARROW_S, arrow_tip, scenario_wind_mps, wind_label
from flightuq.geodesy import forward
from flightuq.scenario import Scenario

POLICY_COLOR = "#2ca02c"  # green, as the paper's Figure 2
BASELINE_COLOR = "#5b7a99"  # grey-blue
OTHER_COLOR = "#8e44ad"  # purple: any contingency / heuristic
RING_MULTIPLES = (1.0, 2.0)
_RING_POINTS = 97
WIND_COLOR = "#0082c8"
# Turbulence zones by MIL-F-8785C level 1-7: yellow (light, 3), orange (moderate, 4), red (severe, 6).
TURBULENCE_COLORS = ("#faf096", "#fae15a", "#f5c81e", "#f08c14", "#e15a14", "#c81e1e", "#820028")


def turbulence_color(level: int) -> str:
    return TURBULENCE_COLORS[min(max(int(level), 1), len(TURBULENCE_COLORS)) - 1]


def controller_color(name: str) -> str:
    """Track colour of a controller: policy green, baseline grey-blue, anything else purple."""
    return {"policy": POLICY_COLOR, "baseline": BASELINE_COLOR}.get(str(name), OTHER_COLOR)


def range_ring(lat_deg: float, lon_deg: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of the geodesic circle of `radius_m` around a point, closed."""
    azimuths = np.linspace(-180.0, 180.0, _RING_POINTS)
    lat, lon, _ = forward(
        np.full(_RING_POINTS, lat_deg),
        np.full(_RING_POINTS, lon_deg),
        azimuths,
        np.full(_RING_POINTS, radius_m),
    )
    return lat, lon


def draw_scenario(ax: Axes, scenario: Scenario) -> list[Artist]:
    """Detectors (black dots) with rings at 1x and 2x range, the goal line, the start region and, where the
    scenario has them, turbulence zones and the wind (`draw_weather`); returns legend handles."""
    for d in scenario.detectors:
        for multiple, style in zip(RING_MULTIPLES, ("-", "--"), strict=True):
            lat, lon = range_ring(d.lat_deg, d.lon_deg, multiple * d.range_m)
            ax.plot(lon, lat, style, color="black", lw=0.9, zorder=4)
        ax.plot(d.lon_deg, d.lat_deg, "o", color="black", ms=6, zorder=5)
    goal = scenario.goal
    line = ax.axvline if goal.line == "meridian" else ax.axhline
    line(goal.at_deg, color="#d62728", ls="--", lw=1.4, zorder=4)
    (lat0, lat1), (lon0, lon1) = scenario.start.lat_deg, scenario.start.lon_deg
    ax.add_patch(Rectangle((lon0, lat0), lon1 - lon0, lat1 - lat0, fill=False, ec="white", lw=1.2, zorder=4))
    ax.plot((lon0 + lon1) / 2, (lat0 + lat1) / 2, "*", color="white", mec="black", ms=11, zorder=5)
    return [
        Line2D([], [], marker="o", color="black", ls="", label="detector"),
        Line2D([], [], color="black", lw=0.9, label="1x range"),
        Line2D([], [], color="black", lw=0.9, ls="--", label="2x range"),
        Line2D([], [], color="#d62728", ls="--", label="goal line"),
        Line2D([], [], marker="*", color="white", mec="black", ls="", ms=11, label="start"),
        *draw_weather(ax, scenario),
    ]


def draw_weather(ax: Axes, scenario: Scenario) -> list[Artist]:
    """Turbulence zones (translucent discs ringed in their severity's colour) and the wind as an arrow from
    the start region's centre to where it carries the air in an hour (a randomised wind: at the middle of
    its ranges, the label giving them); returns legend handles, none in still air."""
    handles: list[Artist] = []
    for level in sorted({z.severity for z in scenario.turbulence_zones}):
        color = turbulence_color(level)
        for z in (z for z in scenario.turbulence_zones if z.severity == level):
            lat, lon = range_ring(z.lat_deg, z.lon_deg, z.radius_m)
            ax.fill(lon, lat, color=color, alpha=0.25, lw=0, zorder=3)
            ax.plot(lon, lat, color=color, lw=1.4, zorder=4)
        handles.append(Patch(fc=color, ec=color, alpha=0.6, label=f"{severity_name(level)} turbulence"))
    handles += _draw_cells(ax, scenario)
    wind = scenario_wind_mps(scenario)
    if wind is not None:
        lat0, lon0 = float(np.mean(scenario.start.lat_deg)), float(np.mean(scenario.start.lon_deg))
        tip_lat, tip_lon = arrow_tip(lat0, lon0, *wind)
        ax.annotate(
            "",
            xy=(tip_lon, tip_lat),
            xytext=(lon0, lat0),
            arrowprops={
                "arrowstyle": "-|>",
                "color": WIND_COLOR,
                "lw": 2.0,
                "mutation_scale": 16,
                "shrinkA": 0,
                "shrinkB": 0,
            },
            zorder=6,
        )
        label = (
            f"{wind_label(scenario.wind.speed_mps, scenario.wind.from_deg)} ({ARROW_S / 3600:g} h of drift)"
        )
        handles.append(Line2D([], [], color=WIND_COLOR, lw=2.0, marker=">", markevery=[-1], label=label))
    return handles


def draw_tracks(ax: Axes, episodes: Sequence[Episode]) -> list[Line2D]:
    """Each episode's track, each segment coloured by the controller that flew it (`controller[i]` flies
    from state i to i + 1), a start marker (circle) and an end marker (cross); returns legend handles."""
    seen: dict[str, str] = {}
    for episode in episodes:
        lon, lat = np.asarray(episode.lon_deg), np.asarray(episode.lat_deg)
        if len(lon) == 0:
            continue
        points = np.column_stack([lon, lat])
        names = [str(c) for c in episode.controller[: len(points) - 1]]
        colors = [controller_color(n) for n in names]
        seen.update(zip(names, colors, strict=True))
        ax.add_collection(
            LineCollection(np.stack([points[:-1], points[1:]], axis=1), colors=colors, lw=2, zorder=6)
        )
        ax.plot(lon[0], lat[0], "o", mfc="white", mec="black", ms=6, zorder=7)
        ax.plot(lon[-1], lat[-1], "X", color="black", ms=7, zorder=7)
    handles = [Line2D([], [], color=c, lw=2, label=n) for n, c in sorted(seen.items())]
    if handles:
        handles += [
            Line2D([], [], marker="o", mfc="white", mec="black", ls="", label="track start"),
            Line2D([], [], marker="X", color="black", ls="", label="track end"),
        ]
    return handles


def _draw_cells(ax: Axes, scenario: Scenario) -> list[Artist]:
    """Turbulence cells: a fixed one as a zone's disc; one drawn per episode as the box its centre is drawn
    from (dashed, in its most severe level's colour), since no one place is where it is."""
    handles: list[Artist] = []
    for c in scenario.turbulence_cells:
        color = turbulence_color(c.severity[1])
        fixed = all(lo == hi for lo, hi in (c.lat_deg, c.lon_deg, c.radius_m, c.severity))
        if fixed:
            lat, lon = range_ring(c.lat_deg[0], c.lon_deg[0], c.radius_m[0])
            ax.fill(lon, lat, color=color, alpha=0.25, lw=0, zorder=3)
            ax.plot(lon, lat, color=color, lw=1.4, zorder=4)
            label = f"{severity_name(c.severity[0])} turbulence cell"
            handles.append(Patch(fc=color, ec=color, alpha=0.6, label=label))
            continue
        (lat0, lat1), (lon0, lon1) = c.lat_deg, c.lon_deg
        ax.add_patch(Rectangle((lon0, lat0), lon1 - lon0, lat1 - lat0, fill=False, ec=color, ls="--", lw=1.2))
        label = f"moving cell centres ({c.radius_m[0] / 1000:g}-{c.radius_m[1] / 1000:g} km)"
        handles.append(Line2D([], [], color=color, ls="--", label=label))
    return handles
