"""The extended grid: every run by (schedule, target rule, lambda_e), where an effect on u_e appears and where
the critics run away; and the scale of the exploration bonus against the target rule's pessimism."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.study.data import RunData, StudyData
from flightuq.study.findings import final_summary
from flightuq.study.verdicts import threshold

# E[min(X1, X2)] = mu - sigma / sqrt(pi) for two members N(mu, sigma^2): pair_min's pessimism per bootstrap,
# with sigma^2 the members' spread, i.e. u_e.
PAIR_MIN_PESSIMISM = 1.0 / math.sqrt(math.pi)


@dataclass(frozen=True)
class GridRow:
    run: RunData
    success: float | None
    max_u_e: float | None
    max_q: float | None
    effect: float | None  # run-mean batch u_e / the lambda_e = 0 reference's over the same steps
    # The largest such ratio between two lambda_e = 0 seeds (the noise floor; None under two seeds)
    noise: float | None = None

    @property
    def effect_seen(self) -> bool:
        """Beyond `effect_ratio` and beyond what two seeds of lambda_e = 0 differ by."""
        r = max(threshold("effect_ratio"), self.noise or 0.0)
        return self.effect is not None and (self.effect >= r or self.effect <= 1 / r)


def reference_for(run: RunData, runs: list[RunData]) -> RunData | None:
    """The lambda_e = 0 run of the same target rule, seed and scenario (its schedule is immaterial at 0),
    the longest one."""
    same = [
        r
        for r in runs
        if r.lambda_e == 0
        and r is not run
        and r.target_rule == run.target_rule
        and r.seed == run.seed
        and r.config.get("scenario") == run.config.get("scenario")
    ]
    return max(same, key=lambda r: r.steps_done) if same else None


def mean_u_e_ratio(run: RunData, ref: RunData) -> float | None:
    s, u = run.series("u_e")
    s0, u0 = ref.series("u_e")
    end = min(s[-1] if len(s) else 0, s0[-1] if len(s0) else 0)
    a, b = u[s <= end], u0[s0 <= end]
    if not len(a) or not len(b) or np.mean(b) <= 0:
        return None
    return float(np.mean(a) / np.mean(b)) if np.all(np.isfinite(a)) else float("inf")


def noise_ratio(run: RunData, runs: list[RunData]) -> float | None:
    """The largest run-mean u_e ratio (either way up) between two lambda_e = 0 seeds of `run`'s target rule
    and scenario: how far two identical configurations land apart."""
    same = [
        r
        for r in runs
        if r.lambda_e == 0
        and r.target_rule == run.target_rule
        and r.config.get("scenario") == run.config.get("scenario")
    ]
    ratios = [mean_u_e_ratio(a, b) for i, a in enumerate(same) for b in same[i + 1 :] if a.seed != b.seed]
    ratios = [max(x, 1 / x) for x in ratios if x is not None and 0 < x < math.inf]
    return max(ratios) if ratios else None


def grid_rows(study: StudyData) -> list[GridRow]:
    rows = []
    noise: dict[tuple[str, Any], float | None] = {}  # per (target rule, scenario): one floor for all its runs
    for run in sorted(study.runs, key=lambda r: (r.schedule, r.target_rule, r.lambda_e, r.seed)):
        _, u = run.series("u_e")
        _, q = run.series("q_mean")
        final = final_summary(run)
        success = final["success_rate"] if final else None
        if success is None:
            _, rolling = run.series("success_rate")
            success = float(rolling[-1]) if len(rolling) else None
        ref = reference_for(run, study.runs) if run.lambda_e > 0 else None
        if ref is not None:
            key = (run.target_rule, run.config.get("scenario"))
            if key not in noise:
                noise[key] = noise_ratio(run, study.runs)
        rows.append(
            GridRow(
                run,
                success,
                float(np.max(u)) if len(u) else None,
                float(np.max(q)) if len(q) else None,
                mean_u_e_ratio(run, ref) if ref is not None else None,
                noise[key] if ref is not None else None,
            )
        )
    return rows


def onsets(rows: list[GridRow]) -> list[str]:
    """Per (schedule, target rule): the smallest lambda_e with an effect on u_e and with a divergence."""
    lines = []
    for key in sorted({(r.run.schedule, r.run.target_rule) for r in rows}):
        mine = [r for r in rows if (r.run.schedule, r.run.target_rule) == key and r.run.lambda_e > 0]
        if not mine:
            continue
        effect = min((r.run.lambda_e for r in mine if r.effect_seen), default=None)
        broke = min((r.run.lambda_e for r in mine if r.run.failed), default=None)
        tried = sorted({r.run.lambda_e for r in mine})
        noise = max((r.noise for r in mine if r.noise is not None), default=None)
        beyond = (
            f" (beyond the {noise:.2f}x two lambda_e = 0 seeds differ by)"
            if noise is not None and noise > threshold("effect_ratio")
            else ""
        )
        lines.append(
            f"{key[0]} schedule, {key[1]} target (lambda_e tried: {', '.join(f'{x:g}' for x in tried)}): "
            f"effect on u_e{beyond} {_at(effect, tried[-1])}, divergence or runaway {_at(broke, tried[-1])}"
        )
    return lines


def shaping_scale(study: StudyData) -> dict[str, Any] | None:
    """The median batch u_e of Agent+0 once learning runs, the bonus lambda_e u_e it gives each paper
    weight, and pair_min's pessimism at that spread (module comment)."""
    refs = [r for r in study.main if r.lambda_e == 0]
    values = np.concatenate([r.series("u_e")[1] for r in refs]) if refs else np.zeros(0)
    if not len(values):
        return None
    u_e = float(np.median(values))
    return {
        "median_u_e": u_e,
        "bonus": {lam: lam * u_e for lam in sorted({r.lambda_e for r in study.main}) if lam > 0},
        "pair_min_pessimism": PAIR_MIN_PESSIMISM * math.sqrt(u_e),
    }


def _at(value: float | None, largest: float) -> str:
    return f"at none up to lambda_e = {largest:g}" if value is None else f"from lambda_e = {value:g}"
