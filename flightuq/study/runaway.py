"""Runaway critics: the ensemble's mean Q left the range of returns the scenario allows.

A runaway is a divergence even while every value stays finite (measured: lambda_e = 10 held constant took
u_e to 1.6e10 and the mean Q to 2.4e6 by 20 k steps, against returns of at most ~200, and the NaN guard never
fired). Runs written by a trainer that flags it (`runaway` in the metrics records, `runaway.json`) are read
as flagged; for older runs the same test is made here from the logged `q_mean`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

# Past these bounds by their own magnitude again: the entropy bonus and the lambda_e u_e shaping add a few
# units at most to a return bounded by ~200 (paper scenario), so 2x the bound is out of reach of any policy.
MARGIN = 1.0


def return_bounds(scenario: Mapping[str, Any], gamma: float) -> tuple[float, float]:
    """(low, high) of the discounted return: per-decision reward in [-penalty, 1] (the heading term is in
    [0, 1]; the detection penalty charged at most once per decision), plus the success bonus once."""
    reward = scenario.get("reward", {})
    horizon = 1.0 / (1.0 - gamma)
    penalty = float(reward.get("detection_penalty", 0.0))
    bonus = float(reward.get("success_bonus", 0.0))
    return -penalty * horizon, horizon + bonus


def outside(q_mean: float, bounds: tuple[float, float], margin: float = MARGIN) -> bool:
    low, high = bounds
    if not math.isfinite(q_mean):
        return True
    return q_mean > high + margin * abs(high) or q_mean < low - margin * abs(low)


def first_runaway(
    metrics: Iterable[Mapping[str, Any]], bounds: tuple[float, float] | None
) -> dict[str, Any] | None:
    """The first record the trainer flagged (`runaway`), or whose q_mean is `outside` `bounds` when the
    records carry no flag: {step, q_mean, bounds, source}; None if none."""
    for rec in metrics:
        q = rec.get("q_mean")
        if "runaway" in rec:
            if rec["runaway"]:
                trainer_bounds = [rec.get("q_low"), rec.get("q_high")]
                return {"step": rec["step"], "q_mean": q, "bounds": trainer_bounds, "source": "trainer"}
            continue
        if q is not None and bounds is not None and outside(float(q), bounds):
            return {"step": rec["step"], "q_mean": q, "bounds": list(bounds), "source": "study"}
    return None
