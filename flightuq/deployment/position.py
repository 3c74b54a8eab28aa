"""Where the aircraft is, from its observation alone: contingencies see only what the policy sees.

The observation holds the heading (sin, cos) and, for detector 0, the geodesic distance d and the bearing
relative to the heading; so the aircraft lies on the geodesic that leaves the detector and arrives at the
aircraft heading away from it. Starting with the reversed bearing as the departure azimuth, each Newton-like
step corrects the departure azimuth by the error in the arrival azimuth (the meridians' convergence);
three steps are exact to float32 observation precision (centimetres at 100 km).
"""

from __future__ import annotations

import numpy as np

from flightuq.geodesy import forward, wrap_deg
from flightuq.scenario import Scenario

_ITERATIONS = 3


class Locator:
    """obs (size,) -> (lat_deg, lon_deg, heading_deg) for `scenario`'s observation layout."""

    def __init__(self, scenario: Scenario) -> None:
        if not scenario.detectors:
            raise ValueError(
                f"scenario {scenario.name}: no detector, so a position cannot be read from the observation"
            )
        self.lat0, self.lon0 = scenario.detectors[0].lat_deg, scenario.detectors[0].lon_deg
        self.scale = scenario.observation.distance_scale_m

    def __call__(self, obs: np.ndarray) -> tuple[float, float, float]:
        lat, lon, heading = self.many(np.asarray(obs).reshape(1, -1))
        return float(lat[0]), float(lon[0]), float(heading[0])

    def many(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """obs (n, size) -> (lat_deg, lon_deg, heading_deg), each (n,). One row goes through the same array
        operations as many, so an aircraft located alone or in a batch gets the same bits."""
        o = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        heading = np.degrees(np.arctan2(o[:, 0], o[:, 1]))
        distance = o[:, 5] * self.scale
        to_detector = heading + np.degrees(np.arctan2(o[:, 6], o[:, 7]))
        lat0, lon0 = np.full(len(o), self.lat0), np.full(len(o), self.lon0)
        depart = to_detector + 180.0
        for _ in range(_ITERATIONS):
            lat, lon, arrive = forward(lat0, lon0, depart, distance)
            depart = depart + wrap_deg(to_detector + 180.0 - arrive)
        lat, lon, _ = forward(lat0, lon0, depart, distance)
        at_detector = distance <= 0.0
        return np.where(at_detector, self.lat0, lat), np.where(at_detector, self.lon0, lon), heading
