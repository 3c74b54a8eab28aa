"""A built-in controller that needs no training: turn toward the goal, keep clear of every detector.

It reads only the observation, so it flies either backend. Each decision it aims at the goal direction; when a
detector lies ahead and the straight line would pass inside `clearance_m`, it aims at the tangent of the
clearance circle on the side nearer the goal direction (inside the circle: straight away from the detector).
The heading change is capped at the scenario's maximum per decision.
"""

from __future__ import annotations

import numpy as np

from flightuq.controllers.base import StatelessController
from flightuq.scenario import Scenario


class BaselineController(StatelessController):
    """obs (n, size) or (size,) -> action in [-1, 1] of shape (n, 1) or (1,)."""

    name = "baseline"

    def __init__(self, scenario: Scenario, clearance_ranges: float = 3.0) -> None:
        self.scale = scenario.observation.distance_scale_m
        self.max_change = scenario.action.max_heading_change_deg
        self.clearance_m = np.array([d.range_m * clearance_ranges for d in scenario.detectors])

    def act(self, obs: np.ndarray) -> np.ndarray:
        batch = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        aim = np.arctan2(batch[:, 3], batch[:, 4])  # goal direction relative to heading (rad)
        for j, clearance in enumerate(self.clearance_m):
            dist = batch[:, 5 + 3 * j] * self.scale
            bearing = np.arctan2(batch[:, 6 + 3 * j], batch[:, 7 + 3 * j])  # detector, relative to heading
            off = _wrap(aim - bearing)  # goal direction measured from the line to the detector
            ahead = np.abs(off) < np.pi / 2
            blocked = ahead & (dist * np.abs(np.sin(off)) < clearance)
            tangent = np.arcsin(np.clip(clearance / np.maximum(dist, 1e-9), 0.0, 1.0))
            side = np.where(off >= 0.0, 1.0, -1.0)  # pass on the side the goal direction is already on
            around = np.where(dist > clearance, bearing + side * tangent, bearing + np.pi)
            aim = np.where(blocked, _wrap(around), aim)
        action = np.clip(np.degrees(aim) / self.max_change, -1.0, 1.0).astype(np.float32)[:, None]
        return action if np.ndim(obs) == 2 else action[0]


def _wrap(rad: np.ndarray) -> np.ndarray:
    return (rad + np.pi) % (2 * np.pi) - np.pi
