"""Where each aircraft is relative to the goal line and the detectors: the geodesics one decision needs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.geodesy import inverse, parallel_arc_m, wrap_deg
from flightuq.scenario import Scenario
from flightuq.task.radar import RadarReturn, WeatherRadar


@dataclass(frozen=True)
class Geometry:
    """Per aircraft: arrays of shape (n,) / (n_detectors, n), or floats / tuples of floats for one aircraft.

    goal_distance_m: distance still to fly to the goal line, positive before it and negative past it. For a
        meridian goal it is the arc along the aircraft's parallel; for a parallel goal, the arc along its meridian.
    detector_distance_m, detector_bearing_deg: WGS84 geodesic distance and azimuth to each detector.
    """

    goal_distance_m: Any
    detector_distance_m: Any
    detector_bearing_deg: Any
    # The weather radar ((K, n) arrays, also for one aircraft) where the scenario observes the weather.
    radar: RadarReturn | None = None

    def take(self, start: int, stop: int) -> Geometry:
        """Aircraft [start, stop) of array geometry."""
        return Geometry(
            self.goal_distance_m[start:stop],
            self.detector_distance_m[:, start:stop],
            self.detector_bearing_deg[:, start:stop],
            None if self.radar is None else self.radar.take(start, stop),
        )

    def repeat(self, times: int) -> Geometry:
        """Each aircraft of array geometry `times` times over, in place (a, a, b, b, ...)."""
        return Geometry(
            np.repeat(self.goal_distance_m, times),
            np.repeat(self.detector_distance_m, times, axis=1),
            np.repeat(self.detector_bearing_deg, times, axis=1),
            None if self.radar is None else self.radar.repeat(times),
        )

    @property
    def nearest_detector_m(self) -> Any:
        d = self.detector_distance_m
        return d.min(axis=0) if isinstance(d, np.ndarray) else min(d)


class GeometryModel:
    """Measures `Geometry` for a scenario; built once, the detector arrays reused every decision."""

    def __init__(self, scenario: Scenario) -> None:
        self.goal = scenario.goal
        self._sign = 1.0 if self.goal.direction in ("west", "south") else -1.0
        self._detectors = tuple((d.lat_deg, d.lon_deg) for d in scenario.detectors)
        self._det_lat = np.array([d[0] for d in self._detectors])[:, None]
        self._det_lon = np.array([d[1] for d in self._detectors])[:, None]
        self.radar = WeatherRadar(scenario) if scenario.observation.weather else None

    def goal_distance(self, lat_deg: Any, lon_deg: Any) -> Any:
        if self.goal.line == "meridian":
            return self._sign * parallel_arc_m(lat_deg, wrap_deg(lon_deg - self.goal.at_deg))
        along, _ = inverse(lat_deg, lon_deg, lat_deg * 0.0 + self.goal.at_deg, lon_deg)
        before = (lat_deg - self.goal.at_deg) * self._sign > 0.0
        return (
            np.where(before, along, -along)
            if isinstance(along, np.ndarray)
            else (along if before else -along)
        )

    def measure(self, lat_deg: Any, lon_deg: Any, cells: np.ndarray | None = None) -> Geometry:
        """Geometry for arrays of positions, or for one position given as floats; `cells` the episode's
        turbulence cells for the radar (None: the scenario's nominal ones)."""
        goal = self.goal_distance(lat_deg, lon_deg)
        if not isinstance(lat_deg, np.ndarray):
            pairs = [inverse(lat_deg, lon_deg, dlat, dlon) for dlat, dlon in self._detectors]
            radar = None
            if self.radar is not None:  # arrays of one: the same operations as the vector env's
                radar = self.radar.measure(np.array([lat_deg], float), np.array([lon_deg], float), cells)
            return Geometry(goal, tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), radar)
        shape = (self._det_lat.shape[0], lat_deg.shape[0])
        dist, az = inverse(
            np.broadcast_to(lat_deg, shape).ravel(),
            np.broadcast_to(lon_deg, shape).ravel(),
            np.broadcast_to(self._det_lat, shape).ravel(),
            np.broadcast_to(self._det_lon, shape).ravel(),
        )
        radar = None if self.radar is None else self.radar.measure(lat_deg, lon_deg, cells)
        return Geometry(goal, dist.reshape(shape), az.reshape(shape), radar)
