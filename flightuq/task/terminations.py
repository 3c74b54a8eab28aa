"""Detection probability and the conditions that end an episode (arrays or floats alike)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from flightuq.numeric import namespace
from flightuq.scenario import Detector


def detection_probability(distance_m: Any, range_m: float) -> Any:
    """p_d = exp(-(d / range)^2) for one detector."""
    x = distance_m / range_m
    return namespace(x).exp(-(x * x))


class DetectionModel:
    """Combined probability over independent detectors: p_d = 1 - prod_j (1 - p_j)."""

    def __init__(self, detectors: tuple[Detector, ...]) -> None:
        self.ranges = tuple(d.range_m for d in detectors)

    def probability(self, detector_distance_m: Sequence[Any]) -> Any:
        """Per-detector distances (rows of an (n_detectors, n) array, or floats) -> combined p_d."""
        p = None
        for distance, range_m in zip(detector_distance_m, self.ranges, strict=True):
            pj = detection_probability(distance, range_m)
            # 1 - (1 - p)(1 - pj) rearranged: no cancellation when the probabilities are tiny.
            p = pj if p is None else p + pj - p * pj
        return p

    @staticmethod
    def sample(p_d: Any, uniforms: Any) -> Any:
        """Detected where u < p_d, u ~ U[0, 1) drawn by the env from its own generator."""
        return uniforms < p_d


def goal_crossed(goal_distance_m: Any) -> Any:
    """On or past the goal line in the goal direction."""
    return goal_distance_m <= 0.0


def step_limit_reached(decisions: Any, max_decisions: int) -> Any:
    return decisions >= max_decisions
