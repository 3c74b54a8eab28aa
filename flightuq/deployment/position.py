"""Where the aircraft is, from its observation alone: contingencies see only what the policy sees.

The observation holds the heading (sin, cos) and, for detector 0, the geodesic distance d and the bearing
relative to the heading; so the aircraft lies on the geodesic that leaves the detector and arrives at the
aircraft heading away from it. Starting with the reversed bearing as the departure azimuth, each Newton-like
step corrects the departure azimuth by the error in the arrival azimuth (the meridians' convergence);
three steps are exact to float32 observation precision (centimetres at 100 km).
"""

from __future__ import annotations

import math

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
        o = np.asarray(obs, dtype=np.float64).reshape(-1)
        heading = math.degrees(math.atan2(o[0], o[1]))
        distance = float(o[5]) * self.scale
        to_detector = heading + math.degrees(math.atan2(o[6], o[7]))
        if distance <= 0.0:
            return self.lat0, self.lon0, heading
        depart = to_detector + 180.0
        for _ in range(_ITERATIONS):
            lat, lon, arrive = forward(self.lat0, self.lon0, depart, distance)
            depart += float(wrap_deg(to_detector + 180.0 - arrive))
        lat, lon, _ = forward(self.lat0, self.lon0, depart, distance)
        return float(lat), float(lon), heading
