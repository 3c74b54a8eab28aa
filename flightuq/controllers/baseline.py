"""A built-in controller that needs no training: turn toward the goal, keep clear of every detector and of
the turbulence the weather radar shows.

It reads only the observation, so it flies either backend. Each decision it aims at the goal direction; when a
hazard lies ahead and the straight line would pass inside its clearance circle, it aims at the tangent of that
circle on the side nearer the goal direction (inside the circle: straight away from the hazard). The heading
change is capped at the scenario's maximum per decision.

- Detectors: a circle of `clearance_ranges` detector ranges round each.
- Weather (scenarios with `[observation] weather = true`): the radar gives each zone's edge distance e and
  the bearing to its centre, not its radius. With R the largest radius the scenario can draw (over its zones
  and cells' ranges), the circle of radius R + `weather_margin_m` about the point at e + R along that bearing
  contains the true disc (radius r <= R, centre at e + r: the distance between the centres, R - r, plus r is
  R), and touches it where the radar says the edge is; so the tangent clears the cell by at least the
  margin whatever its radius. Empty radar slots (severity 0) are ignored.
"""

from __future__ import annotations

import numpy as np

from flightuq.controllers.base import StatelessController
from flightuq.scenario import Scenario


class BaselineController(StatelessController):
    """obs (n, size) or (size,) -> action in [-1, 1] of shape (n, 1) or (1,)."""

    name = "baseline"

    def __init__(
        self, scenario: Scenario, clearance_ranges: float = 3.0, weather_margin_m: float = 5000.0
    ) -> None:
        self.scale = scenario.observation.distance_scale_m
        self.max_change = scenario.action.max_heading_change_deg
        self.clearance_m = np.array([d.range_m * clearance_ranges for d in scenario.detectors])
        self.radar_columns = radar_columns(scenario)  # first column of each radar slot
        self.cell_radius_m = largest_radius_m(scenario)
        self.weather_margin_m = float(weather_margin_m)

    def act(self, obs: np.ndarray) -> np.ndarray:
        batch = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        aim = np.arctan2(batch[:, 3], batch[:, 4])  # goal direction relative to heading (rad)
        for j, clearance in enumerate(self.clearance_m):
            dist = batch[:, 5 + 3 * j] * self.scale
            bearing = np.arctan2(batch[:, 6 + 3 * j], batch[:, 7 + 3 * j])  # detector, relative to heading
            aim = _clear(aim, dist, bearing, clearance)
        clearance = self.cell_radius_m + self.weather_margin_m
        for c in self.radar_columns:
            centre = batch[:, c] * self.scale + self.cell_radius_m  # of the circle that holds the cell
            bearing = np.arctan2(batch[:, c + 1], batch[:, c + 2])
            shown = batch[:, c + 3] > 0.0
            aim = np.where(shown, _clear(aim, centre, bearing, clearance), aim)
        action = np.clip(np.degrees(aim) / self.max_change, -1.0, 1.0).astype(np.float32)[:, None]
        return action if np.ndim(obs) == 2 else action[0]


def radar_columns(scenario: Scenario) -> list[int]:
    """The observation index of each weather radar slot's edge distance (its bearing and severity follow);
    empty without the radar."""
    from flightuq.task.observation import observation_names

    names = observation_names(scenario)
    return [
        i for i, name in enumerate(names) if name.startswith("weather") and name.endswith("_edge_distance")
    ]


def largest_radius_m(scenario: Scenario) -> float:
    """The largest turbulence radius the scenario can put on the radar (its zones, its cells' ranges)."""
    radii = [z.radius_m for z in scenario.turbulence_zones if z.severity > 0]
    radii += [c.radius_m[1] for c in scenario.turbulence_cells]
    return float(max(radii, default=0.0))


def _clear(aim: np.ndarray, dist: np.ndarray, bearing: np.ndarray, clearance: float) -> np.ndarray:
    """`aim`, or where the straight line toward it passes within `clearance` of a point `dist` away at
    `bearing` (both relative to the heading), the tangent of that circle on the goal's side (inside the
    circle: straight away from its centre)."""
    off = _wrap(aim - bearing)  # goal direction measured from the line to the hazard
    ahead = np.abs(off) < np.pi / 2
    blocked = ahead & (dist * np.abs(np.sin(off)) < clearance)
    tangent = np.arcsin(np.clip(clearance / np.maximum(dist, 1e-9), 0.0, 1.0))
    side = np.where(off >= 0.0, 1.0, -1.0)  # pass on the side the goal direction is already on
    around = np.where(dist > clearance, bearing + side * tangent, bearing + np.pi)
    return np.where(blocked, _wrap(around), aim)


def _wrap(rad: np.ndarray) -> np.ndarray:
    return (rad + np.pi) % (2 * np.pi) - np.pi
