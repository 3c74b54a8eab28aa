"""Uncertainty fields: u_e and u_a of a policy's decisions on a lat/lon grid, averaged over headings.

The paper's Figures 2 and 3: for every grid point the observation is built for each of `headings` evenly
spaced headings (no episode needed: the observation is a pure function of position and heading), the policy
picks its action there, and the critics' (u_e, u_a) for that (s, a) are averaged over the headings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightuq.scenario import Scenario
from flightuq.task.observation import Observer

Policy = Callable[[np.ndarray], np.ndarray]  # (B, obs) -> (B, act)
Uncertainty = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]  # -> u_e (B,), u_a (B,)


@dataclass(frozen=True)
class UncertaintyField:
    """`u_e[i, j]`, `u_a[i, j]` at (`lat_deg[i]`, `lon_deg[j]`), each the mean over `headings_deg`."""

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    headings_deg: np.ndarray
    u_e: np.ndarray
    u_a: np.ndarray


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


def uncertainty_field(
    policy: Policy,
    uncertainty: Uncertainty,
    scenario: Scenario,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    headings: int = 8,
    batch: int = 8192,
) -> UncertaintyField:
    """Evaluate the field on the grid `lat_deg` × `lon_deg` (see the module docstring)."""
    headings_deg = np.linspace(-180.0, 180.0, headings, endpoint=False)
    lat, lon, hdg = np.meshgrid(lat_deg, lon_deg, headings_deg, indexing="ij")
    obs = Observer(scenario).observe(lat.ravel(), lon.ravel(), hdg.ravel())
    u_e, u_a = np.empty(len(obs)), np.empty(len(obs))
    for start in range(0, len(obs), batch):
        chunk = obs[start : start + batch]
        u_e[start : start + batch], u_a[start : start + batch] = uncertainty(chunk, policy(chunk))
    shape = (len(lat_deg), len(lon_deg), headings)
    return UncertaintyField(
        np.asarray(lat_deg),
        np.asarray(lon_deg),
        headings_deg,
        u_e.reshape(shape).mean(axis=2),
        u_a.reshape(shape).mean(axis=2),
    )
