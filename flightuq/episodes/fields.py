"""Uncertainty fields: u_e and u_a of a policy's decisions on a lat/lon grid, averaged over headings.

The paper's Figures 2 and 3: for every grid point the observation is built for each of `headings` evenly
spaced headings (no episode needed: the observation is a pure function of position and heading), the policy
picks its action there, and the critics' (u_e, u_a) for that (s, a) are averaged over the headings.

The geodesics (goal distance, detector distances and azimuths) depend on the position only, so they are
measured once per grid cell and repeated over the headings; only the heading terms (sin/cos of the heading
and of the bearings relative to it) are computed per (cell, heading), by `Observer.from_geometry`, the same
code `Observer.observe` ends in. That takes the geodesic cost (~200 ns an element) out of the x headings.
No torch here: any `(obs) -> (u_e, u_a)` source works (an agent's, or a synthetic one in tests).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.callables import Policy, PolicyUncertainty, Uncertainty
from flightuq.channels import WATCHED, scores
from flightuq.fileio import atomic_open
from flightuq.scenario import Scenario
from flightuq.task.geometry import Geometry
from flightuq.task.observation import Observer

# Rows (cells x headings) per call of the uncertainty source in `policy_field`; the source chunks its own
# network forward, this only bounds the observation memory (65 536 x 8 float32 = 2 MB).
FIELD_BATCH = 65_536


@dataclass(frozen=True)
class UncertaintyField:
    """`u_e[i, j]`, `u_a[i, j]` at (`lat_deg[i]`, `lon_deg[j]`), each the mean over `headings_deg`."""

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    headings_deg: np.ndarray
    u_e: np.ndarray
    u_a: np.ndarray

    def channel(self, name: str) -> np.ndarray:
        """The map of "epistemic" (u_e), "aleatoric" (u_a), or "both": the larger of the two per cell (for
        fields of normalised scores, where the two share a scale)."""
        if name not in WATCHED:
            raise ValueError(f"channel {name!r}: must be one of {', '.join(WATCHED)}")
        return scores(name, self.u_e, self.u_a)

    def scored(
        self, score: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    ) -> UncertaintyField:
        """The same field with (u_e, u_a) replaced by `score(u_e, u_a)` (a normalisation)."""
        s_e, s_a = score(self.u_e, self.u_a)
        return replace(self, u_e=np.asarray(s_e, np.float64), u_a=np.asarray(s_a, np.float64))


def heading_angles(headings: int) -> np.ndarray:
    """`headings` evenly spaced headings in [-180, 180), degrees."""
    return np.linspace(-180.0, 180.0, headings, endpoint=False)


def scenario_grid(
    scenario: Scenario, n_lat: int = 41, n_lon: int = 81, margin_deg: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """A grid covering the start, the detectors and the goal line, with a margin."""
    lats = [*scenario.start.lat_deg, *(d.lat_deg for d in scenario.detectors)]
    lons = [*scenario.start.lon_deg, *(d.lon_deg for d in scenario.detectors)]
    if scenario.goal.line == "meridian":
        lons.append(scenario.goal.at_deg)
    else:
        lats.append(scenario.goal.at_deg)
    lat = np.linspace(max(min(lats) - margin_deg, -89.0), min(max(lats) + margin_deg, 89.0), n_lat)
    lon = np.linspace(min(lons) - margin_deg, max(lons) + margin_deg, n_lon)
    return lat, lon


class GridObserver:
    """Observations of every (cell, heading) of a lat x lon grid, cell-major and heading-minor (the order of
    `np.meshgrid(lat, lon, headings, indexing="ij")`), with the geodesics measured once per cell."""

    def __init__(
        self, scenario: Scenario, lat_deg: np.ndarray, lon_deg: np.ndarray, headings_deg: np.ndarray
    ) -> None:
        self.observer = Observer(scenario)
        self.headings_deg = np.asarray(headings_deg, dtype=np.float64)
        lat, lon = np.meshgrid(
            np.asarray(lat_deg, np.float64), np.asarray(lon_deg, np.float64), indexing="ij"
        )
        self.cells = lat.size
        self._geometry = self.observer.geometry.measure(lat.ravel(), lon.ravel())

    def observe(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(cells x headings, obs) float32 for cells [start, stop) (row-major over the grid)."""
        stop = self.cells if stop is None else min(stop, self.cells)
        return observe_at_headings(self.observer, self._geometry.take(start, stop), self.headings_deg)


def observe_at_headings(observer: Observer, points: Geometry, headings_deg: np.ndarray) -> np.ndarray:
    """Observations of every point of `points` (array geometry) at every heading, point-major and
    heading-minor, from the geodesics measured once per point. Where the scenario observes the wind they see
    its nominal wind (the middle of its ranges: no episode is at hand), and its weather radar the nominal
    cells (`Weather.nominal_cells`)."""
    h = len(headings_deg)
    n = len(points.goal_distance_m)
    repeated = points.repeat(h)
    wind = None
    if observer.observes_wind:
        wind = tuple(np.full(n * h, w) for w in observer.nominal_wind)
    return observer.from_geometry(repeated, np.tile(headings_deg, n), wind)


def policy_field(
    source: PolicyUncertainty,
    scenario: Scenario,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    headings: int = 36,
    batch: int = FIELD_BATCH,
) -> UncertaintyField:
    """The heading-mean field of `source`'s (u_e, u_a) at (s, pi(s)); about `batch` rows per call (whole
    cells, at least one)."""
    headings_deg = heading_angles(headings)
    grid = GridObserver(scenario, lat_deg, lon_deg, headings_deg)
    u_e, u_a = np.empty(grid.cells), np.empty(grid.cells)
    step = max(1, batch // headings)
    for start in range(0, grid.cells, step):
        stop = min(start + step, grid.cells)
        e, a = source(grid.observe(start, stop))
        u_e[start:stop] = np.asarray(e, np.float64).reshape(stop - start, headings).mean(axis=1)
        u_a[start:stop] = np.asarray(a, np.float64).reshape(stop - start, headings).mean(axis=1)
    shape = (len(lat_deg), len(lon_deg))
    return UncertaintyField(
        np.asarray(lat_deg), np.asarray(lon_deg), headings_deg, u_e.reshape(shape), u_a.reshape(shape)
    )


def uncertainty_field(
    policy: Policy,
    uncertainty: Uncertainty,
    scenario: Scenario,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    headings: int = 8,
    batch: int = 8192,
) -> UncertaintyField:
    """Evaluate the field on the grid `lat_deg` x `lon_deg` (see the module docstring), with the critics'
    `uncertainty(obs, action)` at the action `policy(obs)`."""
    return policy_field(
        lambda obs: uncertainty(obs, policy(obs)), scenario, lat_deg, lon_deg, headings, batch
    )


def minmax(values: np.ndarray) -> np.ndarray:
    """(u - min) / (max - min) over the field itself (0-1; NaNs ignored; a constant field scores 0)."""
    values = np.asarray(values, dtype=np.float64)
    lo, hi = np.nanmin(values), np.nanmax(values)
    return (values - lo) / max(hi - lo, 1e-300)


_ARRAYS = ("lat_deg", "lon_deg", "headings_deg", "u_e", "u_a")


def save_field(
    path: str | Path, field: UncertaintyField, metadata: dict[str, Any], **extra: np.ndarray
) -> Path:
    """`.npz` with the field's axes and maps, the `extra` arrays (e.g. `normalised`) and `metadata` as a JSON
    string under "metadata"; written atomically (the old file or the new one, never half of one)."""
    path = Path(path)
    arrays = {name: np.asarray(getattr(field, name)) for name in _ARRAYS}
    with atomic_open(path) as f:
        np.savez(f, **arrays, **extra, metadata=np.array(json.dumps(metadata)))
    return path


def load_field(path: str | Path) -> tuple[UncertaintyField, dict[str, Any], dict[str, np.ndarray]]:
    """(field, metadata, extra arrays) of a `save_field` file."""
    with np.load(path, allow_pickle=False) as data:
        field = UncertaintyField(*(data[name] for name in _ARRAYS))
        metadata = json.loads(str(data["metadata"]))
        extra = {k: data[k] for k in data.files if k not in (*_ARRAYS, "metadata")}
    return field, metadata, extra
