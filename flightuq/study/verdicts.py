"""Verdicts: a finding's measured numbers over seeds, what each seed says, and held / did not hold /
inconclusive by the bootstrap 95 % CI over seeds of a per-seed value against the rule's threshold
(`Evidence`): a CI straddling its threshold, or from fewer than MIN_SEEDS seeds, is inconclusive, never held.
Every threshold is fixed here with its reason, and none is tuned to make a finding hold. Rules changed after
runs had been looked at, each to demand what the paper claims or to say what the seeds can tell: finding 2
needs an actual reduction (after the long run, where a slower rise had been counted as the claimed faster
decay), finding 3 a reduction that exists (after the quick run), finding 1 reads fall times at a level shared
by the curves compared instead of half-lives from each curve's own peak (a curve that stayed higher longer
could count as faster), and every rule went from a majority of seeds to the CI over them;
docs/reproduction/README.md says so too."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from flightuq.study.statistics import ABOVE, MIN_SEEDS, STRADDLES, Interval, ci_verdict, seed_interval

HELD, NOT_HELD, INCONCLUSIVE, NOT_RUN = "held", "did not hold", "inconclusive", "not run"
SUPPORTS, AGAINST, UNCLEAR = "supports", "against", "unclear"


@dataclass(frozen=True)
class Threshold:
    name: str
    value: float
    reason: str


THRESHOLDS = {
    t.name: t
    for t in (
        Threshold(
            "majority",
            2 / 3,
            "a seed's outcome (the details) by 2/3 of its agents; finding 6: the share of engaged episodes "
            "that hand over, back and reach the goal must exceed 2/3 by its CI",
        ),
        Threshold(
            "smooth_fraction",
            0.05,
            "batch u_e is smoothed over 5 % of a run's records: one log interval is noisy",
        ),
        Threshold(
            "peak_shift",
            0.05,
            "an earlier peak must lead by >= 5 % of the run: less is within the smoothing window",
        ),
        Threshold(
            "half_life_ratio",
            0.8,
            "faster decay: fall time (the step after which the smoothed batch u_e stays below half the "
            "seed's highest peak) <= 0.8x Agent+0's, as the mean log ratio over seeds; read at the log "
            "spacing of a smoothed curve",
        ),
        Threshold(
            "ratio_reduction",
            0.75,
            "finding 2 supported when u_e(200k)/u_e(100k) of lambda_e=1e-3 is below 1 (a reduction, as the "
            "paper's 0.19) and <= 0.75x lambda_e=0's (the paper: 0.19 vs 0.37, 0.51x); no reduction (>= 1) or "
            ">= 1x lambda_e=0's contradicts",
        ),
        Threshold(
            "correlation_gain",
            0.1,
            "finding 3 supported when corr(u_e(100k), drop) exceeds lambda_e=0's by >= 0.1; "
            "<= 0 contradicts (rank correlations over a smooth map shift by a few hundredths between snapshots)",
        ),
        Threshold(
            "reduction_needed",
            1.0,
            "finding 3 is judged only where the agent's field-mean u_e fell between the snapshots (ratio < 1): "
            "where it rose there is no reduction to locate (unclear)",
        ),
        Threshold("success", 0.9, "'reaches the target': >= 90 % success in the final kinematic evaluation"),
        Threshold(
            "success_fail", 0.8, "below 80 % success contradicts 'reaches the target' (80-90 %: unclear)"
        ),
        Threshold(
            "alike_success",
            0.1,
            "'behave alike': success rates within 10 points and mean decisions within 10 %",
        ),
        Threshold("decayed", 0.05, "'once lambda_e has decayed': lambda_e at the end <= 5 % of its start"),
        Threshold(
            "often", 0.5, "'often diverges': at least half of the lambda_e = 1 runs diverge or run away"
        ),
        Threshold(
            "effect_ratio",
            1.5,
            "extended grid: an effect is a run-mean batch u_e >= 1.5x or <= 1/1.5x the "
            "lambda_e = 0 run of the same target rule and seed over the same steps, and beyond the largest such "
            "ratio between two lambda_e = 0 seeds where there are two (one seed: indicative only)",
        ),
    )
}


def threshold(name: str) -> float:
    return THRESHOLDS[name].value


@dataclass(frozen=True)
class Measure:
    """One number per seed (or per agent and seed); `paper` its value in the paper where it gives one."""

    name: str
    values: tuple[float, ...]
    paper: float | None = None
    fmt: str = ".3g"

    @property
    def n(self) -> int:
        return len(self.finite)

    @property
    def finite(self) -> list[float]:
        return [v for v in self.values if v is not None and np.isfinite(v)]

    def text(self) -> str:
        vals = self.finite
        if not vals:
            return "n/a"
        mean = float(np.mean(vals))
        spread = (
            f" (range {min(vals):{self.fmt}}–{max(vals):{self.fmt}}, n={len(vals)})"
            if len(vals) > 1
            else " (n=1)"
        )
        paper = f"; paper {self.paper:{self.fmt}}" if self.paper is not None else ""
        return f"{mean:{self.fmt}}{spread}{paper}"


@dataclass(frozen=True)
class Evidence:
    """One rule's test: the bootstrap CI of the mean over seeds of a per-seed value against its threshold.
    `says` is HELD when the whole CI lies on the claim's side (`supports_above`: above the threshold), NOT_HELD
    when it lies wholly on the other, INCONCLUSIVE when it straddles it or rests on fewer than MIN_SEEDS
    seeds. `noise`: how far apart the same value lies for two runs of the control configuration (the largest
    difference over pairs of its seeds), None without two of them."""

    name: str
    interval: Interval
    threshold: float
    supports_above: bool
    says: str
    noise: float | None = None
    episodes: int = 1
    fmt: str = ".3g"

    def n_text(self) -> str:
        seeds = self.interval.agents
        return f"n = {seeds} seed{'s' if seeds != 1 else ''}" + (
            f" × {self.episodes} episodes" if self.episodes > 1 else ""
        )

    def text(self) -> str:
        i, f = self.interval, self.fmt
        side = ">" if self.supports_above else "<"
        spread = f.lstrip("+")  # a distance: no sign
        noise = (
            f"; two identical configurations differ by up to {self.noise:{spread}}"
            if self.noise is not None
            else ""
        )
        ci = (
            f"[{i.low:{f}}, {i.high:{f}}] ({i.level:.0%} CI, {self.n_text()})"
            if i.from_enough_seeds
            else f"({self.n_text()}: no CI under {MIN_SEEDS} seeds)"
        )
        return f"{self.name}: {i.estimate:{f}} {ci}; claim {side} {self.threshold:{f}}: {self.says}{noise}"

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "interval": self.interval.to_dict(),
            "threshold": self.threshold,
            "supports_above": self.supports_above,
            "says": self.says,
            "noise": self.noise,
            "episodes": self.episodes,
        }


def ci_status(interval: Interval, threshold_value: float, supports_above: bool) -> str:
    """HELD / NOT_HELD / INCONCLUSIVE of a CI against a threshold (`Evidence`)."""
    if not interval.from_enough_seeds:
        return INCONCLUSIVE
    side = ci_verdict(interval, threshold_value)
    if side == STRADDLES:
        return INCONCLUSIVE
    return HELD if (side == ABOVE) == supports_above else NOT_HELD


def evidence(
    name: str,
    per_seed: Mapping[int, float],
    threshold_value: float,
    supports_above: bool,
    *,
    control: Mapping[int, float] | None = None,
    episodes: int = 1,
    fmt: str = ".3g",
) -> Evidence | None:
    """`Evidence` of the finite per-seed values (None without any); `control`: the same value of each seed of
    the control configuration, for the noise floor."""
    values = [float(v) for v in per_seed.values() if v is not None and np.isfinite(v)]
    if not values:
        return None
    interval = seed_interval(values, episodes=episodes)
    says = ci_status(interval, threshold_value, supports_above)
    return Evidence(
        name, interval, threshold_value, supports_above, says, noise_floor(control or {}), episodes, fmt
    )


def noise_floor(control: Mapping[int, float]) -> float | None:
    """The largest difference of a value between two seeds of one configuration (None below two seeds)."""
    values = [float(v) for v in control.values() if v is not None and np.isfinite(v)]
    return float(max(values) - min(values)) if len(values) >= 2 else None


def all_of(found: Sequence[Evidence | None]) -> str:
    """A claim resting on several rules: HELD when each holds, NOT_HELD when any fails, else INCONCLUSIVE."""
    says = [e.says if e is not None else INCONCLUSIVE for e in found]
    if says and all(s == HELD for s in says):
        return HELD
    return NOT_HELD if NOT_HELD in says else INCONCLUSIVE


@dataclass(frozen=True)
class Verdict:
    finding: int
    claim: str
    status: str
    criterion: str
    measures: tuple[Measure, ...] = ()
    per_seed: Mapping[int, str] = field(default_factory=dict)
    details: tuple[str, ...] = ()  # lines the report shows under the finding
    note: str = ""  # why it is inconclusive / not run, or the likely reason it did not hold
    evidence: tuple[Evidence, ...] = ()  # the rules' CIs the status rests on

    @property
    def supporting(self) -> int:
        return sum(v == SUPPORTS for v in self.per_seed.values())

    @property
    def seeds(self) -> int:
        return len(self.per_seed)

    def support_text(self) -> str:
        if not self.per_seed:
            return "no seeds"
        against = sum(v == AGAINST for v in self.per_seed.values())
        return f"{self.supporting} of {self.seeds} seeds support, {against} contradict"


def aggregate(per_seed: Mapping[int, str]) -> str:
    """HELD / NOT_HELD when a `majority` of the seeds supports / contradicts, else INCONCLUSIVE."""
    n = len(per_seed)
    if n == 0:
        return INCONCLUSIVE
    need = threshold("majority") * n - 1e-9
    values = list(per_seed.values())
    if values.count(SUPPORTS) >= need:
        return HELD
    if values.count(AGAINST) >= need:
        return NOT_HELD
    return INCONCLUSIVE


def combine(outcomes: list[str]) -> str:
    """One seed's outcome from its agents' (a `majority` of them decides, as over seeds)."""
    status = aggregate(dict(enumerate(outcomes)))
    return {HELD: SUPPORTS, NOT_HELD: AGAINST}.get(status, UNCLEAR)


def three_way(value: float | None, support_if: bool, against_if: bool) -> str:
    if value is None or not np.isfinite(value):
        return UNCLEAR
    return SUPPORTS if support_if else AGAINST if against_if else UNCLEAR
