"""The random-switching control: hands control over as often, and for as long, as a monitored arm did, but
without looking at the uncertainty. Without it a benefit of the monitor cannot be credited to the score.

The rule has the monitor's shape, with coin flips for the scores. While the policy flies (the decision
before was the policy's and was not a release), each decision hands over with probability `rate`; the
contingency then flies D decisions, the handing-over one included, and the policy takes the next one back
(a release decision, where no hand-over is drawn, as the monitor's release decision is the policy's). D is
geometric on {1, 2, ...} with mean `mean_hold`: the memoryless choice, i.e. after every contingency
decision the hold ends with the same probability 1 / mean_hold, which is the only information a measured
mean gives; `mean_hold` = inf holds to the episode's end.

`switching_rates(episodes)` measures (rate, mean_hold) from a monitored arm's episodes with the same
definitions: rate = hand-overs / decisions where one could happen (policy-flown decisions that were not
a release, plus the hand-over decisions themselves); mean_hold = contingency decisions that were followed
by another decision / releases, the geometric's maximum-likelihood mean when episodes that end under the
contingency cut holds short (decisions per hand-over, `decisions_per_engagement`, is reported beside it:
that plain ratio is biased low by those cut holds).

Draws come from two `np.random.Generator`s per aircraft (coins, holds), spawned from its episode's reset
seed and a fixed stream tag (so they are not the env's own draws), drawn up front for the decision limit:
an aircraft's coin flips depend neither on the batch it flies in nor on the limit, and arms on the same seeds
are paired.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.channels import POLICY, WATCHED
from flightuq.deployment.batch_monitor import GateStep, deciding_many
from flightuq.errors import ConfigError

STREAM = 0x5157_4954  # the SeedSequence tag of this control's draws, beside the episode seed


@dataclass(frozen=True)
class SwitchingRates:
    """What a monitored arm measured, and the control's parameters derived from it."""

    rate: float  # hand-overs per decision at which one could happen
    mean_hold: float  # geometric mean hold (module docstring); inf when nothing was handed back
    engagements: int
    opportunities: int
    contingency_decisions: int
    hold_trials: int  # contingency decisions followed by another decision
    releases: int
    decisions_per_engagement: float  # contingency decisions / hand-overs (NaN without hand-overs)

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in vars(self).items()
        }


def switching_rates(episodes: Sequence[Any]) -> SwitchingRates:
    """(rate, mean_hold) of the module docstring from the controller lanes of `episodes`."""
    engagements = opportunities = under = trials = releases = 0
    for ep in episodes:
        lane = np.asarray(ep.controller[: ep.decisions]) != POLICY  # the contingency flew decision k
        before = np.r_[False, lane[:-1]]  # ... and decision k - 1
        handed = lane & ~before
        back = ~lane & before
        engagements += int(handed.sum())
        releases += int(back.sum())
        opportunities += int((~before).sum())
        under += int(lane.sum())
        trials += int(lane[:-1].sum())
    rate = engagements / opportunities if opportunities else math.nan
    mean_hold = trials / releases if releases else (math.inf if engagements else math.nan)
    return SwitchingRates(
        rate=rate,
        mean_hold=mean_hold,
        engagements=engagements,
        opportunities=opportunities,
        contingency_decisions=under,
        hold_trials=trials,
        releases=releases,
        decisions_per_engagement=under / engagements if engagements else math.nan,
    )


def matched(rate: float | None, mean_hold: float | None, engagements: int) -> tuple[float, float]:
    """(rate, mean hold) a control can draw from a monitored arm's measured ones; None or a non-finite value
    where nothing was measured (`SwitchingRates.to_dict` writes those as None): no opportunity to hand over
    is rate 0; no hold measured is a hold to the episode's end if the arm handed over, else any hold (1: a
    hold that is never drawn)."""
    rate = 0.0 if rate is None or not math.isfinite(rate) else float(rate)
    if mean_hold is None or not math.isfinite(mean_hold):
        mean_hold = math.inf if engagements else 1.0
    return rate, float(mean_hold)


class RandomSwitching:
    """The control of the module docstring, a gate for `fly_monitored_batch`.

    `channel` and `release` are not used to switch: they are what confident-action filters its candidates
    with (the monitored arm's), and the channel the events report. `engage` is NaN (no threshold)."""

    def __init__(
        self, rate: float, mean_hold: float, *, channel: str = "both", release: float = math.nan
    ) -> None:
        if not (0.0 <= rate <= 1.0):
            raise ConfigError(f"random switching rate {rate}: must be a probability in [0, 1]")
        if not (mean_hold >= 1.0):  # also refuses NaN
            raise ConfigError(f"random switching mean hold {mean_hold}: must be >= 1 decision (or inf)")
        if channel not in WATCHED:
            raise ConfigError(f"random switching channel {channel}: must be one of {', '.join(WATCHED)}")
        self.rate, self.mean_hold, self.channel = float(rate), float(mean_hold), channel
        self.engage, self.release = math.nan, float(release)
        self.engaged = np.zeros(0, dtype=bool)

    @classmethod
    def like(
        cls, rates: SwitchingRates, *, channel: str = "both", release: float = math.nan
    ) -> RandomSwitching:
        """The control matched to a monitored arm's measured rates (`matched`: also where it had no
        opportunity to hand over or never handed back)."""
        rate, mean_hold = matched(rates.rate, rates.mean_hold, rates.engagements)
        return cls(rate, mean_hold, channel=channel, release=release)

    def reset(self, seeds: Sequence[int], horizon: int) -> None:
        """Draw each aircraft's coins and holds for `horizon` decisions from its episode seed."""
        n = len(seeds)
        self._coins = np.empty((n, horizon))
        self._holds = np.empty((n, horizon))
        for i, seed in enumerate(seeds):
            # Coins and holds from two streams: each sequence's start does not depend on the horizon.
            coins, holds = (
                np.random.default_rng(s) for s in np.random.SeedSequence([int(seed), STREAM]).spawn(2)
            )
            self._coins[i] = coins.random(horizon)
            self._holds[i] = self.draw_holds(holds, horizon)
        self.engaged = np.zeros(n, dtype=bool)
        self._decision = np.zeros(n, dtype=np.int64)
        self._taken = np.zeros(n, dtype=np.int64)  # holds drawn so far
        self._left = np.zeros(n)  # contingency decisions left in the current hold

    def draw_holds(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """`count` hold lengths: geometric on {1, 2, ...} with mean `mean_hold` (inf: forever)."""
        if math.isinf(self.mean_hold):
            return np.full(count, math.inf)
        return rng.geometric(1.0 / self.mean_hold, count).astype(np.float64)

    def step(self, idx: np.ndarray, s_e: np.ndarray, s_a: np.ndarray) -> GateStep:
        """Advance the aircraft `idx` one decision (the scores only fill the events)."""
        epistemic, score = deciding_many(self.channel, s_e, s_a)
        was = self.engaged[idx]
        k = self._decision[idx]
        engaging = ~was & (self._coins[idx, k] < self.rate)
        left = self._left[idx]
        releasing = was & (left <= 0)
        hold = self._holds[idx, self._taken[idx]]
        self._taken[idx] += engaging
        self._left[idx] = np.where(engaging, hold - 1, np.where(was, left - 1, 0))
        engaged = (was & ~releasing) | engaging
        self.engaged[idx] = engaged
        self._decision[idx] += 1
        reasons = {
            int(
                j
            ): f"random switching: hands over with probability {self.rate:.3g}, holds {hold[j]:g} decisions"
            for j in np.flatnonzero(engaging)
        }
        for j in np.flatnonzero(releasing):
            reasons[int(j)] = "random switching: hold over"
        return GateStep(engaged, engaging | releasing, epistemic, score, reasons)
