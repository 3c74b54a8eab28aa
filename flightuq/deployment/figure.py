"""The paper's Figure 2 for a deploy run: the watched uncertainty's field behind the monitored tracks."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flightuq.callables import PolicyUncertainty
from flightuq.deployment.normalisation import Normaliser
from flightuq.episodes.episode import Episode
from flightuq.episodes.fields import policy_field, scenario_grid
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
    from flightuq.figures import plot_field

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
    return plot_field(
        shown, scenario, channel=channel, out=out, episodes=episodes, title=title, scale=normaliser.method
    )
