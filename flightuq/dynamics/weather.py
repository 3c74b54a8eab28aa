"""Weather both backends fly in: a steady wind drawn once per episode, and turbulence by position.

- **Wind.** `[wind] speed_mps` and `from_deg` (the meteorological convention: the true direction it blows
  *from*), each fixed or a [min, max] range drawn once per episode from the env's own stream, so the same
  seed gives the same wind on either backend. Backends take it as the vector it blows *towards*, north and
  east components in m/s (JSBSim's `atmosphere/wind-north-fps` / `-east-fps` convention).
- **Turbulence.** A MIL-F-8785C probability-of-exceedance level (0 none … 7; light 3, moderate 4, severe 6)
  at each position: the most severe of `[turbulence] severity` (everywhere) and of every
  `[[turbulence_zones]]` disc (geodesic radius) containing the position. JSBSim flies its own Dryden
  turbulence at that level; the kinematic model a calibrated per-decision disturbance (`turbulence.py`).
- **Moving cells.** `[[turbulence_cells]]` are discs like zones whose centre, radius and severity are ranges,
  drawn once per episode from the env's own stream after the wind (`CELL_DRAWS` per cell: presence, lat,
  lon, radius, severity), so the same seed gives the same cells on either backend and in single and vector
  envs. The episode's cells travel with the aircraft state (`AircraftState.cells`, (n, cells, 4): lat, lon,
  radius, level; level 0 where a cell is absent). Scenarios without cells take no draws for them: their
  episodes, fixed zones included, are bit-identical to those before cells existed.

Scenarios without either are still air: no draws are taken for it, so their episodes are bit-identical to
those before weather existed.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flightuq.geodesy import inverse
from flightuq.numeric import namespace
from flightuq.scenario import SEVERITY_LEVELS, Scenario, Turbulence, Wind

WIND_DRAWS = 2  # U[0,1) draws per reset when the wind is randomised: speed, direction
# U[0,1) draws per decision where the scenario has turbulence anywhere: the kinematic model's heading,
# along-track and cross-track disturbance and its upset draw (JSBSim flies its own turbulence).
TURBULENCE_DRAWS = 4
CELL_DRAWS = 5  # U[0,1) draws per cell per reset: presence, lat, lon, radius, severity
CELL_COLUMNS = ("lat_deg", "lon_deg", "radius_m", "level")  # the last axis of `AircraftState.cells`


def without_weather(scenario: Scenario) -> Scenario:
    """The same scenario in still air (what a user who ignores the weather trains on); the observation keeps
    its wind columns if it has them, so a policy of either flies both."""
    return dataclasses.replace(
        scenario,
        wind=Wind((0.0, 0.0), (0.0, 0.0)),
        turbulence=Turbulence(0),
        turbulence_zones=(),
        turbulence_cells=(),
        name=f"{scenario.name} (still air)",
    )


def severity_name(level: int) -> str:
    """The pilots' name of a MIL-F-8785C level where it has one, else "level N"."""
    names = {v: k for k, v in SEVERITY_LEVELS.items()}
    return names.get(int(level), f"level {int(level)}")


def wind_towards(speed_mps: Any, from_deg: Any) -> tuple[Any, Any]:
    """(north, east) components (m/s) of a wind of `speed_mps` blowing from `from_deg`."""
    xp = namespace(speed_mps)
    rad = xp.radians(from_deg)
    return -speed_mps * xp.cos(rad), -speed_mps * xp.sin(rad)


def wind_from(north_mps: Any, east_mps: Any) -> tuple[Any, Any]:
    """(speed m/s, from_deg in [0, 360)) of the wind vector (north, east) it blows towards."""
    xp = namespace(north_mps)
    speed = xp.hypot(north_mps, east_mps)
    return speed, xp.degrees(xp.arctan2(-east_mps, -north_mps)) % 360.0


class Weather:
    """A scenario's weather: the episode's wind from its draws, the turbulence level at positions."""

    def __init__(self, scenario: Scenario) -> None:
        wind = scenario.wind
        self._speed = wind.speed_mps
        self._from = wind.from_deg
        self.randomised_wind = wind.speed_mps[0] != wind.speed_mps[1] or wind.from_deg[0] != wind.from_deg[1]
        self.has_wind = wind.speed_mps[1] > 0.0
        self.cells = scenario.turbulence_cells
        self.wind_draws = WIND_DRAWS if self.randomised_wind else 0
        self.reset_draws = self.wind_draws + CELL_DRAWS * len(self.cells)
        self.background_level = scenario.turbulence.severity
        self.zones = tuple(z for z in scenario.turbulence_zones if z.severity > self.background_level)
        self._zone_lat = np.array([z.lat_deg for z in self.zones])
        self._zone_lon = np.array([z.lon_deg for z in self.zones])
        self._zone_radius = np.array([z.radius_m for z in self.zones])
        self._zone_level = np.array([z.severity for z in self.zones], dtype=np.int64)
        cell_levels = [c.severity[1] for c in self.cells]
        self.max_level = max([self.background_level, *(z.severity for z in self.zones), *cell_levels])
        bounds = np.array(
            [[*c.lat_deg, *c.lon_deg, *c.radius_m, *c.severity] for c in self.cells], float
        ).reshape(-1, 8)
        self._cell_lo = bounds[:, 0::2].reshape(len(self.cells), 4)
        self._cell_span = (bounds[:, 1::2] - bounds[:, 0::2]).reshape(len(self.cells), 4)
        self._cell_p = np.array([c.probability for c in self.cells])
        self.has_turbulence = self.max_level > 0
        self.decision_draws = TURBULENCE_DRAWS if self.has_turbulence else 0

    @property
    def still_air(self) -> bool:
        return not (self.has_wind or self.has_turbulence)

    def episode_wind(self, draws: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(north, east) m/s per aircraft. `draws` (n, `reset_draws`) U[0,1) map onto the ranges; a fixed
        wind needs none (pass None, or n rows of nothing: shape (n, 0))."""
        n = 1 if draws is None else draws.shape[0]
        if self.randomised_wind:
            assert draws is not None and draws.shape[1] == WIND_DRAWS, "a randomised wind needs its draws"
            speed = self._speed[0] + (self._speed[1] - self._speed[0]) * draws[:, 0]
            direction = self._from[0] + (self._from[1] - self._from[0]) * draws[:, 1]
        else:
            speed, direction = np.full(n, self._speed[0]), np.full(n, self._from[0])
        north, east = wind_towards(speed, direction)
        return north + 0.0, east + 0.0  # + 0.0: a calm wind is +0.0, not -0.0

    def episode_cells(self, draws: np.ndarray) -> np.ndarray:
        """(n, cells, 4) lat, lon, radius, level per aircraft from `draws` (n, `CELL_DRAWS` x cells) U[0,1)
        (the reset draws after the wind's). Level 0 marks a cell absent this episode."""
        n, k = draws.shape[0], len(self.cells)
        u = draws.reshape(n, k, CELL_DRAWS)
        out = self._cell_lo + self._cell_span * u[:, :, 1:]
        # Whole levels, each of min..max equally likely (u < 1, so floor never reaches max + 1).
        out[:, :, 3] = self._cell_lo[:, 3] + np.floor((self._cell_span[:, 3] + 1.0) * u[:, :, 4])
        out[:, :, 3] *= u[:, :, 0] < self._cell_p
        return out

    def nominal_cells(self, n: int) -> np.ndarray:
        """(n, cells, 4): every cell present at the middle of its ranges, the severity rounded up; what
        observations off an episode (fields on grids) see, as they see the middle of the wind's ranges."""
        mid = self._cell_lo + self._cell_span / 2.0
        mid[:, 3] = np.ceil(mid[:, 3])
        return np.broadcast_to(mid, (n, *mid.shape)).copy()

    def level(self, lat_deg: Any, lon_deg: Any, cells: np.ndarray | None = None) -> Any:
        """MIL-F-8785C level at positions: an int64 array for arrays, an int for floats. `cells`: the
        episode's (n, cells, 4) (`episode_cells`), needed where the scenario has cells."""
        if not isinstance(lat_deg, np.ndarray):
            if not self.zones and not self.cells:  # the single env's every decision: no arrays then
                return self.background_level
            return int(self.level(np.array([lat_deg], float), np.array([lon_deg], float), cells)[0])
        if self.cells:
            assert cells is not None, "a scenario with turbulence cells needs the episode's cells"
            return np.maximum(self._zone_level_at(lat_deg, lon_deg), _cell_level_at(lat_deg, lon_deg, cells))
        return self._zone_level_at(lat_deg, lon_deg)

    def _zone_level_at(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        out = np.full(lat_deg.shape, self.background_level, dtype=np.int64)
        if not self.zones:
            return out
        k, n = len(self.zones), lat_deg.shape[0]
        dist, _ = inverse(
            np.broadcast_to(lat_deg, (k, n)).ravel(),
            np.broadcast_to(lon_deg, (k, n)).ravel(),
            np.repeat(self._zone_lat, n),
            np.repeat(self._zone_lon, n),
        )
        inside = dist.reshape(k, n) <= self._zone_radius[:, None]
        return np.maximum(out, np.where(inside, self._zone_level[:, None], 0).max(axis=0))


def _cell_level_at(lat_deg: np.ndarray, lon_deg: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """The most severe level of the cells (n, k, 4) containing each aircraft's position (0 if none)."""
    n, k = cells.shape[0], cells.shape[1]
    dist, _ = inverse(
        np.repeat(lat_deg, k), np.repeat(lon_deg, k), cells[:, :, 0].ravel(), cells[:, :, 1].ravel()
    )
    inside = dist.reshape(n, k) <= cells[:, :, 2]
    return np.where(inside, cells[:, :, 3], 0.0).max(axis=1).astype(np.int64)
