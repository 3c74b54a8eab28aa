"""The random-switching control and the conformal threshold.

`RandomMonitor` is a `Monitor` that ignores the scores: while the policy flies it hands over with
probability `engage_probability` each decision; a hold lasts 1 + Geometric decisions with mean `mean_hold`;
both as the monitored arm it copies measured them (`switching_stats`). Put in that arm's
`SwitchingController` in place of its monitor, the same contingency flies, so a difference between the two
arms is the uncertainty's doing, not the switching's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightuq.deployment.monitor import Monitor, Verdict


@dataclass(frozen=True)
class SwitchingStats:
    """What a monitored arm measured: hand-overs per decision the policy flew, mean decisions per hold."""

    engage_probability: float
    mean_hold: float
    engagements: int
    policy_decisions: int

    def to_dict(self) -> dict[str, float | int]:
        return {
            "engage_probability": self.engage_probability,
            "mean_hold": self.mean_hold,
            "engagements": self.engagements,
            "policy_decisions": self.policy_decisions,
        }


def holds(engaged: np.ndarray) -> tuple[int, list[int]]:
    """(decisions flown by the policy, the length of every contingency hold) of one episode's per-decision
    engaged flags."""
    engaged = np.asarray(engaged, dtype=bool)
    lengths: list[int] = []
    run = 0
    for e in engaged:
        if e:
            run += 1
        elif run:
            lengths.append(run)
            run = 0
    if run:
        lengths.append(run)
    return int((~engaged).sum()), lengths


def switching_stats(episodes: Sequence[np.ndarray]) -> SwitchingStats:
    """`SwitchingStats` pooled over episodes' per-decision engaged flags."""
    policy, lengths = 0, []
    for flags in episodes:
        p, held = holds(flags)
        policy += p
        lengths += held
    probability = len(lengths) / policy if policy else (1.0 if lengths else 0.0)
    mean_hold = float(np.mean(lengths)) if lengths else 1.0
    return SwitchingStats(min(probability, 1.0), mean_hold, len(lengths), policy)


class RandomMonitor(Monitor):
    """Engages at random (module docstring); `seed(s)` before each episode makes its draws that episode's."""

    def __init__(self, like: Monitor, stats: SwitchingStats) -> None:
        super().__init__(like.channel, like.engage, like.release, like.dwell)
        self.stats = stats
        self._rng = np.random.default_rng(0)
        self._left = 0

    def seed(self, seed: int) -> None:
        self._rng = np.random.default_rng([seed, 0x5AFE])

    def reset(self) -> None:
        super().reset()
        self._left = 0

    def step(self, s_e: float, s_a: float) -> Verdict:
        channel, score = self.watched(s_e, s_a)
        switched = False
        if not self.engaged and self._rng.random() < self.stats.engage_probability:
            self.engaged, switched = True, True
            # Geometric on {1, 2, ...} with mean `mean_hold`.
            self._left = int(self._rng.geometric(1.0 / max(self.stats.mean_hold, 1.0)))
        if self.engaged and not switched:
            self._left -= 1
            if self._left <= 0:
                self.engaged, switched = False, True
        reason = "random hand-over" if switched and self.engaged else ("random return" if switched else "")
        return Verdict(self.engaged, switched, channel, score, self.engage, self.release, reason)


def conformal_threshold(scores: np.ndarray, alpha: float) -> float:
    """Split conformal: the ceil((n + 1)(1 - alpha))-th smallest of n calibration scores, so a fresh
    exchangeable score exceeds it with probability <= alpha; +inf where n is too small for alpha."""
    s = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"conformal_threshold: alpha {alpha} outside (0, 1)")
    k = math.ceil((len(s) + 1) * (1.0 - alpha))
    return float(s[k - 1]) if k <= len(s) else math.inf
