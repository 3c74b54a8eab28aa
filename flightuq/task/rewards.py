"""Reward terms. The task's reward is the sum of its terms; each is a small callable with a name.

Terms read a `DecisionContext` whose fields are arrays (many aircraft) or floats and bools (one aircraft).
"""

from __future__ import annotations

from typing import Any, Protocol

from flightuq.geodesy import wrap_deg
from flightuq.numeric import namespace
from flightuq.task.context import DecisionContext


class RewardTerm(Protocol):
    name: str

    def __call__(self, ctx: DecisionContext) -> Any: ...


class HeadingReward:
    """The paper's per-decision reward r = w·exp(-(h / scale)^2), h = heading off the goal direction (deg).

    The weight w is 1 in the paper; 0 switches the shaping off (a sparse task: only the terminal terms)."""

    name = "heading"

    def __init__(self, goal_heading_deg: float, scale_deg: float, weight: float = 1.0) -> None:
        self.goal_heading_deg = goal_heading_deg
        self.scale_deg = scale_deg
        self.weight = weight

    def __call__(self, ctx: DecisionContext) -> Any:
        h = wrap_deg(ctx.state.heading_deg - self.goal_heading_deg) / self.scale_deg
        r = namespace(h).exp(-(h * h))
        return r if self.weight == 1.0 else self.weight * r  # the paper's reward untouched by a multiply


class SuccessBonus:
    """Paid once, on the decision that crosses the goal line."""

    name = "success_bonus"

    def __init__(self, bonus: float) -> None:
        self.bonus = bonus

    def __call__(self, ctx: DecisionContext) -> Any:
        return ctx.success * self.bonus


class DetectionPenalty:
    """Charged once, on the decision the aircraft is detected."""

    name = "detection_penalty"

    def __init__(self, penalty: float) -> None:
        self.penalty = penalty

    def __call__(self, ctx: DecisionContext) -> Any:
        # 0.0 - x, not x * -penalty: an undetected step (nearly all of them) reports 0.0, not -0.0.
        return 0.0 - ctx.detected * self.penalty


class ExpectedDetectionPenalty:
    """The detection penalty's expectation, p_d x penalty, charged on every decision.

    Detection at a decision is a Bernoulli(p_d) draw, so E[penalty x detected] = penalty x p_d: every policy
    has the same expected return as with `DetectionPenalty`, but the critic learns the cost of flying near a
    detector from each transition there instead of from the rare sampled detections. The detection itself
    (ending the episode) stays sampled.
    """

    name = "detection_penalty"

    def __init__(self, penalty: float) -> None:
        self.penalty = penalty

    def __call__(self, ctx: DecisionContext) -> Any:
        return ctx.p_d * namespace(ctx.p_d).logical_not(ctx.failure) * -self.penalty
