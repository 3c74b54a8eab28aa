"""Schedules for the exploration weight lambda_e(t), t = environment steps taken so far.

constant     lambda_0
linear       lambda_0 * max(0, 1 - t / T)                 reaches 0 at t = T
exp          lambda_0 * exp(-t / T)                      e-folding time T (~0.7 % of lambda_0 at 5T)
step         lambda_0 * factor ** floor(t / T)           multiplied by `factor` every T steps
"""

from __future__ import annotations

import math

SCHEDULES = ("constant", "linear", "exp", "step")


def scheduled_value(kind: str, initial: float, t: int, decay_steps: int, factor: float = 0.1) -> float:
    """lambda(t) for schedule `kind` (one of SCHEDULES); see the module docstring."""
    if kind == "constant":
        return initial
    if kind == "linear":
        return initial * max(0.0, 1.0 - t / decay_steps)
    if kind == "exp":
        return initial * math.exp(-t / decay_steps)
    if kind == "step":
        return initial * factor ** (t // decay_steps)
    raise ValueError(f"unknown schedule {kind!r}; allowed: {', '.join(SCHEDULES)}")
