"""Verdicts: a finding's measured numbers over seeds, what each seed says, and held / did not hold /
inconclusive. Every threshold is fixed here with its reason, and none is tuned to make a finding hold. Two
rules were changed after runs had been looked at, both to demand what the paper claims: finding 2 now needs
an actual reduction (after the long run, where a slower rise had been counted as the claimed faster decay)
and finding 3 a reduction that exists (after the quick run); docs/reproduction/README.md says so too."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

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
            "a finding holds (fails) when at least 2/3 of the seeds with data support (contradict) it",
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
            "faster decay: half-life <= 0.8x the reference's (>= 1.25x: slower); the "
            "half-life is read at the log spacing of a smoothed curve",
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
            "lambda_e = 0 run of the same target rule and seed over the same steps (one seed: indicative only)",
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
class Verdict:
    finding: int
    claim: str
    status: str
    criterion: str
    measures: tuple[Measure, ...] = ()
    per_seed: Mapping[int, str] = field(default_factory=dict)
    details: tuple[str, ...] = ()  # lines the report shows under the finding
    note: str = ""  # why it is inconclusive / not run, or the likely reason it did not hold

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
