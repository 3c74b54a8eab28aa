"""The observation: a pure, vectorised function of (lat, lon, heading) and the scenario.

Because it needs no episode, tools evaluate policies and critics on lat/lon/heading grids directly (the
uncertainty fields do exactly that).

| index        | name                      | unit | normalisation                                   |
|--------------|---------------------------|------|-------------------------------------------------|
| 0            | sin(heading)              | -    | heading true, clockwise from north              |
| 1            | cos(heading)              | -    |                                                 |
| 2            | goal distance             | m    | / distance_scale_m; > 0 before the line, < 0 past it |
| 3            | sin(goal dir - heading)   | -    | goal dir = heading that crosses the line        |
| 4            | cos(goal dir - heading)   | -    |                                                 |
| 5 + 3j       | detector j distance       | m    | / distance_scale_m (geodesic)                   |
| 6 + 3j       | sin(bearing_j - heading)  | -    | bearing_j = azimuth to detector j               |
| 7 + 3j       | cos(bearing_j - heading)  | -    |                                                 |
| 5 + 3n       | tailwind                  | m/s  | / airspeed; only with `observation.wind = true`  |
| 6 + 3n       | wind to the right         | m/s  | / airspeed (n = number of detectors)            |
| w + 4j       | weather zone j edge distance | m | / distance_scale_m; < 0 inside; only with `observation.weather = true` |
| w + 1 + 4j   | sin(bearing_j - heading)  | -    | bearing_j = azimuth to the zone's centre         |
| w + 2 + 4j   | cos(bearing_j - heading)  | -    | (w = 5 + 3n, + 2 with wind)                     |
| w + 3 + 4j   | weather zone j severity   | -    | MIL-F-8785C level / 7                           |

The wind columns are the episode's steady wind, resolved along and across the aircraft's heading. Where no
episode is at hand (observations on grids), `observe` takes the middle of the scenario's wind ranges unless it
is given a wind.

The weather columns are a radar (`flightuq.task.radar`): the `weather_zones` (K) nearest turbulence zones
and cells, nearest edge first; slots without one read edge distance 1, sin and cos 0, severity 0. Off an
episode they show the scenario's nominal cells (each at the middle of its ranges).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from flightuq.dynamics.weather import wind_towards
from flightuq.numeric import namespace
from flightuq.scenario import Scenario
from flightuq.task.geometry import Geometry, GeometryModel

_PER_DETECTOR = ("distance", "sin_bearing", "cos_bearing")


def observation_names(scenario: Scenario) -> list[str]:
    names = ["sin_heading", "cos_heading", "goal_distance", "sin_goal_bearing", "cos_goal_bearing"]
    for j in range(len(scenario.detectors)):
        names += [f"detector{j}_{n}" for n in _PER_DETECTOR]
    if scenario.observation.wind:
        names += list(_WIND)
    if scenario.observation.weather:
        for j in range(scenario.observation.weather_zones):
            names += [f"weather{j}_{n}" for n in _PER_ZONE]
    return names


_WIND = ("wind_tail", "wind_right")
_PER_ZONE = ("edge_distance", "sin_bearing", "cos_bearing", "severity")


# No two points on WGS84 are further apart than half the equator (20 037.5 km), along a parallel or a geodesic.
MAX_DISTANCE_M = 20_040_000.0


def observation_space(scenario: Scenario) -> spaces.Box:
    names = observation_names(scenario)
    d_max = MAX_DISTANCE_M / scenario.observation.distance_scale_m
    high = np.array([d_max if n.endswith("distance") else 1.0 for n in names], dtype=np.float32)
    low = np.array(
        [
            0.0 if n.startswith("detector") and n.endswith("_distance") else -h
            for n, h in zip(names, high, strict=True)
        ],
        dtype=np.float32,
    )
    return spaces.Box(low=low, high=high, dtype=np.float32)


class Observer:
    """Builds observations for a scenario; `observe` for positions, `from_geometry` when geometry is at hand."""

    def __init__(self, scenario: Scenario, geometry: GeometryModel | None = None) -> None:
        self.geometry = geometry or GeometryModel(scenario)
        self._sin_goal = math.sin(math.radians(scenario.goal.heading_deg))
        self._cos_goal = math.cos(math.radians(scenario.goal.heading_deg))
        self._scale = scenario.observation.distance_scale_m
        self.observes_wind = scenario.observation.wind
        self._airspeed = scenario.aircraft.airspeed_mps
        wind = scenario.wind
        self.nominal_wind = wind_towards(sum(wind.speed_mps) / 2.0, sum(wind.from_deg) / 2.0)
        self.observes_weather = scenario.observation.weather
        self.size = len(observation_names(scenario))

    def observe(
        self,
        lat_deg: Any,
        lon_deg: Any,
        heading_deg: Any,
        wind: tuple[Any, Any] | None = None,
        cells: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations of shape (n, size), float32, for aircraft at the given positions and headings
        (and winds, (north, east) m/s towards; the scenario's nominal wind if None; and turbulence cells,
        (n, cells, 4) as `Weather.episode_cells` gives them, the nominal cells if None)."""
        lat, lon, hdg = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(x, np.float64)) for x in (lat_deg, lon_deg, heading_deg))
        )
        if self.observes_wind:
            north, east = self.nominal_wind if wind is None else wind
            wind = tuple(np.broadcast_to(np.asarray(w, np.float64), hdg.shape).ravel() for w in (north, east))
        return self.from_geometry(self.geometry.measure(lat.ravel(), lon.ravel(), cells), hdg.ravel(), wind)

    def from_geometry(
        self, geometry: Geometry, heading_deg: Any, wind: tuple[Any, Any] | None = None
    ) -> np.ndarray:
        """(n, size) float32 for array geometry, or (size,) for a single aircraft's float geometry.

        `wind` (north, east m/s towards) fills the wind columns where the scenario observes it (calm if None)."""
        xp = namespace(heading_deg)
        h = xp.radians(heading_deg)
        sin_h, cos_h = xp.sin(h), xp.cos(h)
        # sin/cos of (goal direction - heading) by the difference formulas: no more trigonometry per aircraft.
        sin_g, cos_g = self._sin_goal, self._cos_goal
        columns = [
            sin_h,
            cos_h,
            geometry.goal_distance_m / self._scale,
            sin_g * cos_h - cos_g * sin_h,
            cos_g * cos_h + sin_g * sin_h,
        ]
        for distance, bearing in zip(
            geometry.detector_distance_m, geometry.detector_bearing_deg, strict=True
        ):
            rel = xp.radians(bearing) - h
            columns += [distance / self._scale, xp.sin(rel), xp.cos(rel)]
        if self.observes_wind:
            north, east = (0.0, 0.0) if wind is None or wind[0] is None else wind
            columns += [
                (north * cos_h + east * sin_h) / self._airspeed,
                (east * cos_h - north * sin_h) / self._airspeed,
            ]
        if self.observes_weather:
            columns += self._radar_columns(xp, geometry, h)
        if xp is np:
            out = np.empty((len(heading_deg), self.size), dtype=np.float32)
            for i, column in enumerate(columns):
                out[:, i] = column
            return out
        return np.array(columns, dtype=np.float32)

    def _radar_columns(self, xp: Any, geometry: Geometry, h: Any) -> list[Any]:
        radar = geometry.radar
        assert radar is not None, "a scenario that observes the weather measures its radar"
        columns: list[Any] = []
        for j in range(radar.edge_m.shape[0]):
            edge, bearing, severity, present = (
                a[j] for a in (radar.edge_m, radar.bearing_deg, radar.severity, radar.present)
            )
            if xp is not np:  # one aircraft: its floats, through the same formulas
                edge, bearing, severity, present = (
                    float(edge[0]),
                    float(bearing[0]),
                    float(severity[0]),
                    present[0],
                )
            rel = xp.radians(bearing) - h
            if xp is np:
                sin_rel, cos_rel = np.where(present, np.sin(rel), 0.0), np.where(present, np.cos(rel), 0.0)
            else:
                sin_rel, cos_rel = (xp.sin(rel), xp.cos(rel)) if present else (0.0, 0.0)
            columns += [edge / self._scale, sin_rel, cos_rel, severity]
        return columns
