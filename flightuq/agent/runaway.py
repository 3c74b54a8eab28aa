"""Runaway critics: the ensemble's values left the range the scenario's returns allow, while staying finite.

A divergence need not be a NaN: with lambda_e = 10 held constant, u_e ran to 1.6e10 and the critics' mean Q
to 2.4e6 against returns of at most 200, with every value finite. Each metrics record is checked against the
bounds below (from the interval's update statistics); a flagged record is a runaway.

Returns the scenario allows (`return_range`), discount gamma, horizon H = 1 / (1 - gamma):

    heading reward      r_h in [0, 1] every decision                  -> [0, H]
    success bonus       b once, on the decision that crosses the goal  -> [0, b]
    detection penalty   P once (on_detection), or p_d P every decision (expected): in expectation P times
                        the probability of being detected from here on, since a decision charges p_d P
                        exactly while detection there happens with probability p_d -> [-P, 0] either way

    R_lo = H * (sum of per-decision lows) + (sum of one-off lows)        paper: -200
    R_hi = H * (sum of per-decision highs) + (sum of one-off highs)      paper:  100 + 100 = 200

The critics' mu estimate the mean of the return, so the expectation bound for `expected` is the one that
holds (a single sampled return of a lucky loiterer can approach -P H, its mean cannot).

What the agent adds to the scenario's returns (`q_bounds`), from the interval's means (the UPDATE_STATS):

    entropy     the soft target adds -alpha log pi(a'|s') at every next state: E = -gamma H alpha mean(log pi),
                on the side its sign points to: lo0 = R_lo + min(E, 0), hi0 = R_hi + max(E, 0), S0 = hi0 - lo0
    lambda_e    B_e = min(lambda_e(t) u_e H, S0) on the high side: the bonus at its current weight times the
                batch u_e, worth at most the span S0 itself
    lambda_a    B_a = min(lambda_a u_a H, S0) on the low side, likewise

    lo = lo0 - B_a      hi = hi0 + B_e      q_low = lo - m (hi - lo)      q_high = hi + m (hi - lo)   (m = MARGIN)
    u_e_high = ((q_high - q_low) / 2)^2: the largest population variance of member means inside [q_low, q_high]

    runaway:  q_mean < q_low  or  q_mean > q_high  or  u_e > u_e_high

Why the cap at S0: a bonus worth more than the whole range of the task's returns has replaced the task as
what the critics learn, which is the paper's divergence (the agent drives u_e up instead of exploring it
away). Uncapped, the bound follows the runaway up: u_e grows with the square of the critics' scale, so
lambda_e u_e H outgrows any mean Q (measured, paper scenario, lambda_e = 10 held, 64-wide networks: u_e 1.6e3
and q_mean 377 at 4 k steps, where the uncapped bonus term alone was 1.6e6). A healthy run stays far below
the cap (lambda_e = 0.01, exp schedule: lambda_e u_e H < 0.1 against S0 ~ 400 over its first 20 k steps).

The margin m = 1 (the allowed interval is three times the span): mu is a fit that overshoots its targets
early in training, and the shaping and entropy terms are interval means rather than bounds; a runaway grows
geometrically, so one span of slack delays the flag by only a few log intervals.

Without a scenario (a non-flightuq env) there is no range, and no record is flagged; likewise for a
scenario whose reward has a term this module does not know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

# One span of slack each side of the range (module docstring).
MARGIN = 1.0
# Values that go into runaway.json, in this order.
RECORD_KEYS = ("step", "q_mean", "q_low", "q_high", "lambda_e", "u_e", "u_e_high")


@dataclass(frozen=True)
class ReturnRange:
    """Bounds of the scenario's reward: the summed per-decision terms and the once-only terms."""

    per_decision: tuple[float, float]
    once: tuple[float, float]
    gamma: float

    @property
    def horizon(self) -> float:
        return 1.0 / (1.0 - self.gamma)

    @property
    def low(self) -> float:
        return self.horizon * self.per_decision[0] + self.once[0]

    @property
    def high(self) -> float:
        return self.horizon * self.per_decision[1] + self.once[1]


def return_range(scenario: Any, gamma: float) -> ReturnRange | None:
    """The `ReturnRange` of a flightuq scenario's reward terms at discount `gamma`; None without a scenario or
    with a reward term not listed in the module docstring."""
    if scenario is None:
        return None
    from flightuq.task.rewards import DetectionPenalty, ExpectedDetectionPenalty, HeadingReward, SuccessBonus
    from flightuq.task.task import Task

    per, once = [0.0, 0.0], [0.0, 0.0]
    for term in Task(scenario).reward_terms:
        if isinstance(term, HeadingReward):
            per[1] += 1.0  # exp(-x^2) is in (0, 1]
        elif isinstance(term, SuccessBonus):
            once = [once[0] + min(term.bonus, 0.0), once[1] + max(term.bonus, 0.0)]
        elif isinstance(term, DetectionPenalty | ExpectedDetectionPenalty):
            once = [once[0] - max(term.penalty, 0.0), once[1] - min(term.penalty, 0.0)]
        else:
            return None
    return ReturnRange((per[0], per[1]), (once[0], once[1]), gamma)


@dataclass(frozen=True)
class QBounds:
    """Where a log interval's mean Q and u_e may lie (module docstring)."""

    q_low: float
    q_high: float
    u_e_high: float

    def verdict(self, q_mean: float | None, u_e: float | None) -> str | None:
        """None when in bounds (or nothing was measured), else what left them, in one phrase."""
        if q_mean is not None and not self.q_low <= q_mean <= self.q_high:
            return f"mean Q {q_mean:.4g} outside [{self.q_low:.4g}, {self.q_high:.4g}]"
        if u_e is not None and u_e > self.u_e_high:
            return f"u_e {u_e:.4g} above {self.u_e_high:.4g}"
        return None


def q_bounds(
    returns: ReturnRange,
    *,
    lambda_e: float,
    lambda_a: float = 0.0,
    u_e: float | None = None,
    u_a: float | None = None,
    entropy_coef: float | None = None,
    log_prob: float | None = None,
    margin: float = MARGIN,
) -> QBounds:
    """The bounds for an interval with these mean statistics (None: no update yet, the term is 0)."""
    h = returns.horizon
    entropy = 0.0
    if entropy_coef is not None and log_prob is not None:
        entropy = -returns.gamma * h * entropy_coef * log_prob
    lo0, hi0 = returns.low + min(entropy, 0.0), returns.high + max(entropy, 0.0)
    span0 = hi0 - lo0
    lo = lo0 - min(lambda_a * _finite(u_a) * h, span0)
    hi = hi0 + min(lambda_e * _finite(u_e) * h, span0)
    q_low, q_high = lo - margin * (hi - lo), hi + margin * (hi - lo)
    return QBounds(q_low, q_high, ((q_high - q_low) / 2.0) ** 2)


def _finite(value: float | None) -> float:
    """0 for a missing statistic (no update yet); an infinite one is capped by the caller's min."""
    return 0.0 if value is None or math.isnan(value) else max(value, 0.0)
