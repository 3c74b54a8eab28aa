"""The monitor's state machine: normalised scores in, "policy or contingency" out, with hysteresis and dwell.

Per decision it takes the channels' scores (s_e, s_a) and the watched channel's score s (for "both", the
larger of the two). While the policy flies, s > engage hands control to the contingency at that very
decision. While the contingency flies, control returns once s < release has held for `dwell` consecutive
decisions (release <= engage is the hysteresis band; dwell guards against chattering on noisy scores).
Engaging is immediate: a safety monitor must not wait to take over.

The thresholds may change between decisions (`set_threshold`: the paper's "dynamically updated during
deployment"); a change applies from the next decision. No torch here: tests drive it with synthetic traces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightuq.channels import WATCHED, deciding
from flightuq.errors import ConfigError

# Defaults from the paper: a z-score of one standard deviation ("no more than a single standard deviation
# above the norm"), 0.6 on the Figure 2 min-max scale; for the Gamma CDF, Phi(1) = 0.841, the fraction of a
# normal sample below one standard deviation, so gamma and z mean the same where u is Gaussian.
DEFAULT_THRESHOLD = {"z": 1.0, "gamma": 0.841, "minmax": 0.6, "robust-minmax": 0.6}
# Release at half the threshold unless told: the paper's single threshold (release = threshold) handed control
# back at the edge of the uncertain region, the policy turned back into it, and the monitor chattered
# (28.6 switches an episode on paper-north against 6.0 at half; docs/deployment.md).
DEFAULT_RELEASE_FRACTION = 0.5


@dataclass(frozen=True)
class Verdict:
    """One decision's outcome: who flies (`engaged`: the contingency), whether that changed, and why."""

    engaged: bool
    switched: bool
    channel: str  # the channel whose score decided ("epistemic" or "aleatoric")
    score: float
    engage: float
    release: float
    reason: str = ""


def check_channel(channel: str, option: str = "--channel") -> str:
    if channel not in WATCHED:
        raise ConfigError(f"{option} {channel}: must be one of {', '.join(WATCHED)}")
    return channel


def check_thresholds(
    method: str, engage: float, release: float | None, dwell: int = 1
) -> tuple[float, float]:
    """(engage, release) validated for the scale `method`; release None: DEFAULT_RELEASE_FRACTION x engage."""
    if not (isinstance(engage, int | float) and math.isfinite(engage) and engage > 0):
        raise ConfigError(f"--threshold {engage}: must be a finite number > 0")
    if method == "gamma" and engage >= 1:
        raise ConfigError(
            f"--threshold {engage}: a Gamma CDF score is below 1, so the threshold must be in (0, 1)"
        )
    release = DEFAULT_RELEASE_FRACTION * engage if release is None else release
    if not (isinstance(release, int | float) and math.isfinite(release)):
        raise ConfigError(f"--release {release}: must be a finite number <= the threshold ({engage})")
    if release > engage:
        raise ConfigError(f"--release {release}: must be <= the threshold ({engage}) (hysteresis band)")
    if method in ("gamma", "minmax") and release <= 0:
        raise ConfigError(f"--release {release}: {method} scores are >= 0, so it must be in (0, {engage}]")
    if not (isinstance(dwell, int) and dwell >= 1):
        raise ConfigError(f"--dwell {dwell}: must be an integer >= 1")
    return float(engage), float(release)


class Monitor:
    """The hysteresis state machine of the module docstring."""

    def __init__(self, channel: str, engage: float, release: float | None = None, dwell: int = 1) -> None:
        self.channel = check_channel(channel)
        if not (isinstance(dwell, int) and dwell >= 1):
            raise ConfigError(f"--dwell {dwell}: must be an integer >= 1")
        self.dwell = dwell
        self.engage = self.release = 0.0
        self.set_threshold(engage, release)
        self.reset()

    def reset(self) -> None:
        """Start of an episode: the policy flies."""
        self.engaged = False
        self._below = 0  # consecutive decisions under release while engaged

    def set_threshold(self, engage: float, release: float | None = None) -> None:
        """New thresholds from the next decision; without `release` the hysteresis band keeps its width."""
        gap = self.engage - self.release
        release = engage - gap if release is None else release
        if not (math.isfinite(engage) and math.isfinite(release) and release <= engage):
            raise ConfigError(
                f"threshold {engage}, release {release}: need finite values with release <= threshold"
            )
        self.engage, self.release = float(engage), float(release)

    def watched(self, s_e: float, s_a: float) -> tuple[str, float]:
        """The channel that decides and its score (for "both" the larger; NaN counts as above any
        threshold)."""
        return deciding(self.channel, s_e, s_a)

    def step(self, s_e: float, s_a: float) -> Verdict:
        """Advance one decision with this decision's scores."""
        channel, score = self.watched(s_e, s_a)
        unknown = math.isnan(score)  # a broken estimate is no reason for confidence
        switched, reason = False, ""
        if not self.engaged:
            if unknown or score > self.engage:
                self.engaged, self._below, switched = True, 0, True
                reason = f"{channel} score {score:.3g} > threshold {self.engage:.3g}"
        else:
            self._below = 0 if unknown or score >= self.release else self._below + 1
            if self._below >= self.dwell:
                self.engaged, self._below, switched = False, 0, True
                reason = f"{channel} score {score:.3g} < release {self.release:.3g}" + (
                    f" for {self.dwell} decisions" if self.dwell > 1 else ""
                )
        return Verdict(self.engaged, switched, channel, score, self.engage, self.release, reason)
