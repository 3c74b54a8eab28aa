"""The monitor's hysteresis for a batch of aircraft: `BatchMonitor` is `Monitor`'s rule elementwise, with
the same validation (it builds a `Monitor` to check its arguments), the same NaN rule (a NaN score counts as
above any threshold) and the same "both" rule (`channels.deciding`: the larger, the epistemic on a tie or a
NaN). A gate's `step` returns a `GateStep` for the aircraft it was given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightuq.channels import BOTH
from flightuq.deployment.monitor import Monitor


@dataclass
class GateStep:
    """One decision of a gate for the aircraft it was given: who flies after it, and what decided."""

    engaged: np.ndarray  # bool (k,): the contingency flies this decision
    switched: np.ndarray  # bool (k,): that changed at this decision
    epistemic: np.ndarray  # bool (k,): the deciding channel is the epistemic one
    score: np.ndarray  # (k,) the deciding channel's score
    reasons: dict[int, str]  # position among the k -> why it switched


class BatchMonitor:
    """`Monitor`'s rule for n aircraft at once (validated by `Monitor` itself): engage when the watched
    score is above `engage` (NaN counts as above), release after `dwell` consecutive decisions under
    `release`. The thresholds are the same for every aircraft and fixed for the batch."""

    def __init__(self, channel: str, engage: float, release: float | None = None, dwell: int = 1) -> None:
        rule = Monitor(channel, engage, release, dwell)
        self.channel, self.engage, self.release, self.dwell = rule.channel, rule.engage, rule.release, dwell
        self.engaged = np.zeros(0, dtype=bool)
        self._below = np.zeros(0, dtype=np.int64)

    def reset(self, seeds: Sequence[int], horizon: int) -> None:
        """A new batch of len(seeds) aircraft; the policy flies each first."""
        self.engaged = np.zeros(len(seeds), dtype=bool)
        self._below = np.zeros(len(seeds), dtype=np.int64)

    def step(self, idx: np.ndarray, s_e: np.ndarray, s_a: np.ndarray) -> GateStep:
        """Advance the aircraft `idx` one decision with their scores."""
        epistemic, score = deciding_many(self.channel, s_e, s_a)
        unknown = np.isnan(score)
        was = self.engaged[idx]
        engaging = ~was & (unknown | (score > self.engage))
        below = np.where(unknown | (score >= self.release), 0, self._below[idx] + 1)
        releasing = was & (below >= self.dwell)
        self._below[idx] = np.where(was & ~releasing, below, 0)
        engaged = (was & ~releasing) | engaging
        self.engaged[idx] = engaged
        name = np.where(epistemic, "epistemic", "aleatoric")
        reasons = {
            int(j): f"{name[j]} score {score[j]:.3g} > threshold {self.engage:.3g}"
            for j in np.flatnonzero(engaging)
        }
        dwelt = f" for {self.dwell} decisions" if self.dwell > 1 else ""
        for j in np.flatnonzero(releasing):
            reasons[int(j)] = f"{name[j]} score {score[j]:.3g} < release {self.release:.3g}" + dwelt
        return GateStep(engaged, engaging | releasing, epistemic, score, reasons)


def deciding_many(channel: str, s_e: np.ndarray, s_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`channels.deciding` elementwise: (the epistemic channel decides, its score)."""
    if channel != BOTH:
        epistemic = np.full(len(s_e), channel == "epistemic")
    else:
        epistemic = np.isnan(s_e) | (~np.isnan(s_a) & (s_e >= s_a))
    return epistemic, np.where(epistemic, s_e, s_a).astype(np.float64)
