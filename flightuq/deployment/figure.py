"""The paper's Figure 2 for a deploy run: the watched uncertainty's field behind the monitored tracks, and
beside it the score the monitor actually compared with the threshold along each flown track.

The field averages over headings at (s, pi(s)); the monitor scores the one (s, pi(s)) the aircraft is in, so a
track can cross a bright part of the field without the monitor engaging (or engage on a dark one). The second
panel shows what decided: each track's score against decision, coloured by who flew it, with the threshold."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from flightuq.callables import PolicyUncertainty
from flightuq.channels import scores
from flightuq.deployment.normalisation import Normaliser
from flightuq.episodes.episode import Episode
from flightuq.episodes.fields import UncertaintyField, policy_field, scenario_grid
from flightuq.figures.heatmap import (
    PANEL_WIDTH_IN,
    draw_heatmap,
    field_panels,
    map_height,
    new_figure,
    save_png,
)
from flightuq.figures.overlays import controller_color, draw_scenario, draw_tracks
from flightuq.scenario import Scenario

HEADINGS = 8  # as descend-uncertainty averages
MAX_CELLS = 200  # per axis


def plot_deployment(
    source: PolicyUncertainty,
    normaliser: Normaliser,
    channel: str,
    scenario: Scenario,
    episodes: Sequence[Episode],
    out: Path,
    threshold: float,
) -> Path:
    """The watched channel's normalised heading-averaged field (for "both" the larger score) behind the
    tracks (policy green, contingency purple, detector black), on the scenario's grid spacing widened to
    the tracks. z scores are unbounded (~200 at the detector), so their colours stop at 3x the threshold."""
    lat, lon = scenario_grid(scenario)
    lats = np.concatenate([lat, *(e.lat_deg for e in episodes)])
    lons = np.concatenate([lon, *(e.lon_deg for e in episodes)])
    step_lat, step_lon = lat[1] - lat[0], lon[1] - lon[0]
    lat = np.arange(lats.min() - step_lat, lats.max() + 2 * step_lat, step_lat)[:MAX_CELLS]
    lon = np.arange(lons.min() - step_lon, lons.max() + 2 * step_lon, step_lon)[:MAX_CELLS]
    shown = policy_field(source, scenario, lat, lon, headings=HEADINGS).scored(normaliser.score)
    cap = ""
    if normaliser.method == "z":
        shown = shown.scored(lambda e, a: (np.minimum(e, 3 * threshold), np.minimum(a, 3 * threshold)))
        cap = f", colours capped at {3 * threshold:g}"
    title = f"{channel} uncertainty, {normaliser.method} score (threshold {threshold:g}{cap})"
    return save_png(
        deployment_figure(shown, scenario, channel, episodes, threshold, normaliser.method, title), out
    )


def deployment_figure(
    shown: UncertaintyField,
    scenario: Scenario,
    channel: str,
    episodes: Sequence[Episode],
    threshold: float,
    method: str,
    title: str,
) -> Figure:
    """Map (field and tracks) and the flown score against decision, side by side."""
    (values, label), *_ = field_panels(shown, channel, method)
    fig = new_figure(2 * PANEL_WIDTH_IN, map_height(shown) + 2.3)
    ax_map, ax_score = fig.subplots(1, 2)
    finite = values[np.isfinite(values)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    mesh = draw_heatmap(ax_map, shown, values, lo, hi if hi > lo else lo + 1.0)
    handles = draw_scenario(ax_map, scenario) + draw_tracks(ax_map, episodes)
    fig.colorbar(mesh, ax=ax_map, label=f"heading-averaged {label}", shrink=0.9)
    ax_map.set_title("field (mean over headings)", fontsize="medium")
    for episode in episodes:
        flown = flown_scores(episode, channel)
        if flown is None:
            continue
        steps = np.arange(len(flown), dtype=np.float64)
        points = np.column_stack([steps, flown])
        colors = [controller_color(str(c)) for c in episode.controller[: len(points) - 1]]
        ax_score.add_collection(
            LineCollection(np.stack([points[:-1], points[1:]], axis=1), colors=colors, lw=1.5)
        )
        ax_score.update_datalim(points[np.isfinite(flown)])
    ax_score.autoscale_view()
    line = ax_score.axhline(threshold, color="red", ls="--", lw=1.2, label=f"threshold {threshold:g}")
    ax_score.set_xlabel("decision")
    ax_score.set_ylabel(f"{channel} score at (s, pi(s)) ({method})")
    ax_score.set_title("what the monitor compared, along each flown track", fontsize="medium")
    fig.legend(handles=[*handles, line], loc="outside lower center", ncols=4, fontsize="small")
    fig.suptitle(title)
    return fig


def flown_scores(episode: Episode, channel: str) -> np.ndarray | None:
    """The normalised score the monitor compared at each state (for "both" the larger); None if not
    recorded."""
    if episode.u_e_norm is None or episode.u_a_norm is None:
        return None
    return np.asarray(scores(channel, episode.u_e_norm, episode.u_a_norm), dtype=np.float64)
