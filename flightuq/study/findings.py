"""The paper's six findings ("Testing Results and Discussion") as pure functions of loaded run data.

Each returns a `Verdict`: the measured numbers over seeds, each seed's outcome (supports / against /
unclear) by the thresholds in `verdicts.THRESHOLDS`, and the verdict by their majority. Agent+0 (lambda_e
= 0) of the same seed is the reference wherever the paper compares with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from flightuq.study.data import DIVERGING_LAMBDA, RunData, StudyData
from flightuq.study.verdicts import (
    AGAINST,
    HELD,
    INCONCLUSIVE,
    NOT_HELD,
    NOT_RUN,
    SUPPORTS,
    UNCLEAR,
    Measure,
    Verdict,
    aggregate,
    combine,
    three_way,
    threshold,
)

CLAIMS = {
    1: "with lambda_e > 0 the batch u_e peaks earlier and decays faster than with lambda_e = 0 (Figure 1)",
    2: "field-mean u_e at 200k is ~19 % of its 100k value for lambda_e = 1e-3 against ~37 % for lambda_e = 0 "
    "(Figure 3)",
    3: "for lambda_e > 0 the reduction concentrates where u_e was high, not only where reward is high (Figure 3)",
    4: "all agents reach the target and behave alike once lambda_e has decayed",
    5: "lambda_e = 1 often diverges in training",
    6: "deployment with the aleatoric monitor at 0.6 (min-max scale) switches to the heuristic in the "
    "high-uncertainty region and back, and still reaches the goal (Figure 2)",
}


def agent_label(lambda_e: float) -> str:
    """The paper's names: Agent+0 for lambda_e = 0, Agent-k for 10^-k."""
    if lambda_e == 0:
        return "Agent+0"
    k = -np.log10(lambda_e)
    if abs(k - round(k)) < 1e-9 and k > 0:
        return f"Agent-{round(k)}"
    return f"lambda_e={lambda_e:g}"


def smooth(values: np.ndarray, fraction: float | None = None) -> np.ndarray:
    """Centred moving mean over `fraction` of the records (edges: over the records there are)."""
    fraction = threshold("smooth_fraction") if fraction is None else fraction
    n = len(values)
    w = max(1, round(fraction * n)) | 1
    kernel = np.ones(w)
    return np.convolve(values, kernel, mode="same") / np.convolve(np.ones(n), kernel, mode="same")


def peak_and_half_life(run: RunData) -> tuple[float, float, bool] | None:
    """(step of the smoothed batch u_e's peak, steps from it until the curve first falls to half the peak,
    censored: it never did and the second number is only a lower bound); None without u_e records."""
    steps, u_e = run.series("u_e")
    if len(u_e) < 3:
        return None
    curve = smooth(u_e)
    i = int(np.argmax(curve))
    below = np.nonzero(curve[i:] <= 0.5 * curve[i])[0]
    if below.size:
        return steps[i], steps[i + below[0]] - steps[i], False
    return steps[i], steps[-1] - steps[i], True


# --------------------------------------------------------------------------------------------------
# 1. Earlier peak, faster decay (Figure 1)


def finding_1(study: StudyData) -> Verdict:
    agents = study.agents()
    ref = agents.get(0.0, {})
    details: list[str] = []
    measures: list[Measure] = []
    outcomes: dict[int, list[str]] = {}
    curves: dict[tuple[float, int], tuple[float, float, bool] | None] = {
        (lam, seed): peak_and_half_life(run) for lam, runs in agents.items() for seed, run in runs.items()
    }
    for lam in sorted(agents):
        peaks = [c[0] if c else None for (l2, _), c in curves.items() if l2 == lam]
        halves = [c[1] if c else None for (l2, _), c in curves.items() if l2 == lam]
        measures.append(Measure(f"{agent_label(lam)} peak step", tuple(peaks), fmt=".0f"))
        measures.append(
            Measure(f"{agent_label(lam)} half-life (steps; censored = lower bound)", tuple(halves), fmt=".0f")
        )
    for lam in sorted(x for x in agents if x > 0):
        for seed in agents[lam]:
            if seed not in ref:
                continue
            a, r = curves[(lam, seed)], curves[(0.0, seed)]
            outcome = _earlier_and_faster(a, r, ref[seed].total_steps)
            outcomes.setdefault(seed, []).append(outcome)
            details.append(
                f"{agent_label(lam)} seed {seed}: {_describe_curve(a)} vs Agent+0 {_describe_curve(r)}: {outcome}"
            )
    return _over_agents(
        1,
        f"per agent and seed: peak >= {threshold('peak_shift'):.0%} of the run before Agent+0's and half-life "
        f"<= {threshold('half_life_ratio')}x Agent+0's (smoothed batch u_e)",
        measures,
        outcomes,
        details,
    )


def _earlier_and_faster(a: Any, r: Any, total_steps: int) -> str:
    if a is None or r is None:
        return UNCLEAR
    tol = threshold("peak_shift") * total_steps
    shift = a[0] - r[0]
    earlier = three_way(shift, shift <= -tol, shift >= tol)
    ratio = threshold("half_life_ratio")
    (_, hl_a, cens_a), (_, hl_r, cens_r) = a, r
    if not cens_a and hl_a <= ratio * hl_r:
        faster = SUPPORTS  # a censored reference's half-life is only longer
    elif not cens_r and hl_a >= hl_r / ratio:
        faster = AGAINST  # a censored agent's half-life is only longer
    else:
        faster = UNCLEAR
    if AGAINST in (earlier, faster):
        return AGAINST
    return SUPPORTS if earlier == faster == SUPPORTS else UNCLEAR


def _describe_curve(c: Any) -> str:
    if c is None:
        return "no u_e curve (fewer than 3 u_e records)"
    return f"peak at {c[0]:.0f}, half-life {'>' if c[2] else ''}{c[1]:.0f}"


# --------------------------------------------------------------------------------------------------
# 2. Field-mean u_e ratio 200k / 100k (Figure 3)


def field_ratio(run: RunData, first: int, second: int) -> float | None:
    a, b = run.snapshot(first), run.snapshot(second)
    if a is None or b is None or a.mean() <= 0:
        return None
    return b.mean() / a.mean()


def finding_2(study: StudyData) -> Verdict:
    agents = study.agents()
    steps = study.field_steps
    if len(steps) < 2 or 0.0 not in agents or 1e-3 not in agents:
        return _not_run(2, "needs Agent+0 and Agent-3 runs and two field snapshot steps")
    first, second = steps[0], steps[1]
    r3 = {s: field_ratio(run, first, second) for s, run in agents[1e-3].items()}
    r0 = {s: field_ratio(run, first, second) for s, run in agents[0.0].items()}
    factor = threshold("ratio_reduction")
    per_seed, details = {}, []
    for seed in sorted(set(r3) & set(r0)):
        a, b = r3[seed], r0[seed]
        if a is None or b is None:
            details.append(f"seed {seed}: a field snapshot is missing")
            continue
        # The claim is a reduction to 19 % against 37 %: a faster-growing u_e is not a faster decay.
        per_seed[seed] = three_way(a / b, a < 1 and a <= factor * b, a >= 1 or a >= b)
        rose = " (u_e rose between the snapshots for both)" if min(a, b) >= 1 else ""
        details.append(
            f"seed {seed}: Agent-3 {a:.1%}, Agent+0 {b:.1%} of the step-{first} value{rose}: {per_seed[seed]}"
        )
    return Verdict(
        2,
        CLAIMS[2],
        aggregate(per_seed) if per_seed else INCONCLUSIVE,
        f"per seed: Agent-3's ratio u_e({second})/u_e({first}) below 1 and <= {factor}x Agent+0's; "
        "no reduction (ratio >= 1) or >= 1x Agent+0's contradicts",
        (
            Measure("Agent-3 u_e ratio", tuple(v for v in r3.values() if v is not None), paper=0.19),
            Measure("Agent+0 u_e ratio", tuple(v for v in r0.values() if v is not None), paper=0.37),
        ),
        per_seed,
        tuple(details),
        "" if per_seed else "field snapshots missing",
    )


# --------------------------------------------------------------------------------------------------
# 3. Where the reduction happens (Figure 3)


def goal_proximity(run: RunData, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Grid of -(degrees to the goal line): higher nearer the goal, where the value (the bonus) is high.
    A monotone proxy is enough: the correlations below are rank correlations."""
    goal = (run.scenario or {}).get("goal", {"line": "meridian", "at_deg": 0.0, "direction": "west"})
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    coord = lo if goal.get("line", "meridian") == "meridian" else la
    sign = 1.0 if goal.get("direction", "west") in ("west", "south") else -1.0
    return -sign * (coord - float(goal.get("at_deg", 0.0)))


def reduction_correlations(run: RunData, first: int, second: int) -> tuple[float, float] | None:
    """(rank correlation of u_e at `first` with its drop to `second`, of the goal proximity with it)."""
    a, b = run.snapshot(first), run.snapshot(second)
    if a is None or b is None or a.u_e.shape != b.u_e.shape:
        return None
    drop = (a.u_e - b.u_e).ravel()
    near = goal_proximity(run, a.lat_deg, a.lon_deg).ravel()
    ok = np.isfinite(drop) & np.isfinite(a.u_e.ravel())
    if ok.sum() < 3 or np.ptp(drop[ok]) == 0:
        return None
    return float(spearmanr(a.u_e.ravel()[ok], drop[ok])[0]), float(spearmanr(near[ok], drop[ok])[0])


def finding_3(study: StudyData) -> Verdict:
    agents = study.agents()
    steps = study.field_steps
    if len(steps) < 2 or 0.0 not in agents or not any(lam > 0 for lam in agents):
        return _not_run(3, "needs Agent+0, a lambda_e > 0 agent and two field snapshot steps")
    first, second = steps[0], steps[1]
    corr = {
        (lam, s): reduction_correlations(run, first, second)
        for lam, runs in agents.items()
        for s, run in runs.items()
    }
    gain = threshold("correlation_gain")
    outcomes: dict[int, list[str]] = {}
    details, measures = [], []
    for lam in sorted(agents):
        values = [c for (l2, _), c in corr.items() if l2 == lam and c is not None]
        measures.append(
            Measure(f"{agent_label(lam)} corr(u_e, drop)", tuple(c[0] for c in values), fmt=".2f")
        )
        measures.append(
            Measure(f"{agent_label(lam)} corr(goal proximity, drop)", tuple(c[1] for c in values), fmt=".2f")
        )
    for lam in sorted(x for x in agents if x > 0):
        for seed in agents[lam]:
            a, r = corr[(lam, seed)], corr.get((0.0, seed))
            ratio = field_ratio(agents[lam][seed], first, second)
            if a is None or r is None or ratio is None or ratio >= threshold("reduction_needed"):
                outcome = UNCLEAR
            else:
                d = a[0] - r[0]
                outcome = three_way(d, d >= gain, d <= 0)
            outcomes.setdefault(seed, []).append(outcome)
            rose = f" (its field-mean u_e rose, x{ratio:.2f})" if ratio is not None and ratio >= 1 else ""
            details.append(
                f"{agent_label(lam)} seed {seed}: corr(u_e, drop) {_c(a, 0)} vs Agent+0 {_c(r, 0)}; "
                f"corr(goal proximity, drop) {_c(a, 1)} vs {_c(r, 1)}{rose}: {outcome}"
            )
    return _over_agents(
        3,
        f"per agent and seed where its field-mean u_e fell: Spearman corr(u_e({first}), u_e({first}) - "
        f"u_e({second})) over the field's cells >= Agent+0's + {gain}; <= Agent+0's contradicts",
        measures,
        outcomes,
        details,
    )


def _over_agents(
    n: int, criterion: str, measures: list[Measure], outcomes: dict[int, list[str]], details: list[str]
) -> Verdict:
    """The verdict of a finding judged per (agent, seed): a seed by the majority of its agents."""
    per_seed = {seed: combine(o) for seed, o in sorted(outcomes.items())}
    return Verdict(
        n,
        CLAIMS[n],
        aggregate(per_seed) if per_seed else INCONCLUSIVE,
        criterion + "; a seed by the majority of its agents",
        tuple(measures),
        per_seed,
        tuple(details),
        "" if per_seed else "needs Agent+0 and a lambda_e > 0 agent of the same seed",
    )


def _c(c: tuple[float, float] | None, i: int) -> str:
    return "n/a" if c is None else f"{c[i]:+.2f}"


# --------------------------------------------------------------------------------------------------
# 4. All reach the target and behave alike


def final_summary(run: RunData) -> dict[str, Any] | None:
    """The study's final kinematic evaluation, else the run's last periodic one."""
    return run.final.get("kinematic") or (run.evals[-1] if run.evals else None)


def finding_4(study: StudyData) -> Verdict:
    agents = study.agents()
    per_seed, details = {}, []
    successes: list[float] = []
    for seed in study.seeds():
        runs = [agents[lam][seed] for lam in sorted(agents) if seed in agents[lam]]
        finals = [final_summary(r) for r in runs]
        if len(runs) < 2 or any(f is None for f in finals):
            details.append(f"seed {seed}: no final evaluation for every agent")
            continue
        decayed = all(_decayed(r) for r in runs)
        success = [float(f["success_rate"]) for f in finals]
        decisions = [float(f.get("mean_decisions", np.nan)) for f in finals]
        successes.extend(success)
        spread = max(success) - min(success)
        dec_spread = (max(decisions) - min(decisions)) / max(np.mean(decisions), 1e-9)
        alike = threshold("alike_success")
        if not decayed:
            outcome = UNCLEAR
        elif min(success) >= threshold("success") and spread <= alike and dec_spread <= alike:
            outcome = SUPPORTS
        elif min(success) < threshold("success_fail") or spread > 2 * alike or dec_spread > 2 * alike:
            outcome = AGAINST
        else:
            outcome = UNCLEAR
        per_seed[seed] = outcome
        shown = ", ".join(f"{agent_label(r.lambda_e)} {s:.0%}" for r, s in zip(runs, success, strict=True))
        details.append(
            f"seed {seed}: success {shown}; mean decisions spread {dec_spread:.0%}"
            + ("" if decayed else "; lambda_e had not decayed")
            + f": {outcome}"
        )
    return Verdict(
        4,
        CLAIMS[4],
        aggregate(per_seed) if per_seed else INCONCLUSIVE,
        f"per seed: every agent >= {threshold('success'):.0%} success, success within {threshold('alike_success'):.0%}"
        f" points and mean decisions within {threshold('alike_success'):.0%} (final kinematic evaluation), with "
        f"lambda_e <= {threshold('decayed'):.0%} of its start; < {threshold('success_fail'):.0%} or twice the spread "
        "contradicts",
        (Measure("final success rate (all agents)", tuple(successes), fmt=".2f"),),
        per_seed,
        tuple(details),
    )


def _decayed(run: RunData) -> bool:
    if run.lambda_e == 0:
        return True
    _, lam = run.series("lambda_e")
    return bool(len(lam)) and lam[-1] <= threshold("decayed") * run.lambda_e


# --------------------------------------------------------------------------------------------------
# 5. lambda_e = 1 often diverges


def finding_5(study: StudyData) -> Verdict:
    runs = sorted(study.lambda_one, key=lambda r: r.seed)
    if not runs:
        return _not_run(5, f"no lambda_e = {DIVERGING_LAMBDA:g} run of the paper's design")
    per_seed = {r.seed: SUPPORTS if r.failed else AGAINST for r in runs}
    share = sum(v == SUPPORTS for v in per_seed.values()) / len(per_seed)
    status = HELD if share >= threshold("often") else NOT_HELD if share == 0 else INCONCLUSIVE
    details = tuple(f"seed {r.seed}: {_failure(r)}" for r in runs)
    return Verdict(
        5,
        CLAIMS[5],
        status,
        f"held when >= {threshold('often'):.0%} of the runs diverge (NaN guard) or run away (mean Q out of the "
        "returns' range); none: did not hold",
        (Measure("share diverged or runaway", (share,), fmt=".2f"),),
        per_seed,
        details,
    )


def _failure(run: RunData) -> str:
    if run.diverged is not None:
        return f"diverged at step {run.diverged.get('step')} ({run.diverged.get('what', '')})"
    if run.runaway is not None:
        return f"ran away at step {run.runaway.get('step')} ({run.runaway.get('what', 'runaway')})"
    _, u_e = run.series("u_e")
    return f"stable to step {run.steps_done} (max batch u_e {np.max(u_e) if len(u_e) else float('nan'):.3g})"


# --------------------------------------------------------------------------------------------------
# 6. Deployment behind the aleatoric monitor (Figure 2)


def episode_outcome(episode: Any, policy: str = "policy") -> str:
    """SUPPORTS: handed to the heuristic, back to the policy, and reached the goal; AGAINST: missed the
    goal or never handed back; UNCLEAR: the monitor never engaged on this start."""
    controllers = list(episode.controller[:-1]) if len(episode.controller) > 1 else list(episode.controller)
    away = [i for i, c in enumerate(controllers) if c != policy]
    if episode.outcome != "success":
        return AGAINST
    if not away:
        return UNCLEAR
    returned = any(c == policy for c in controllers[away[0] :])
    return SUPPORTS if returned else AGAINST


def finding_6(deployments: dict[int, Sequence[Any]] | None, reason: str = "") -> Verdict:
    """`deployments`: seed -> the monitored episodes of that seed's deployed agent."""
    if not deployments:
        return _not_run(6, reason or "no deployment was flown")
    per_seed, details, share = {}, [], []
    for seed, episodes in sorted(deployments.items()):
        outcomes = [episode_outcome(e) for e in episodes]
        per_seed[seed] = combine(outcomes)
        share.append(np.mean([e.outcome == "success" for e in episodes]))
        details.append(
            f"seed {seed}: "
            + ", ".join(
                f"episode {e.index} {e.outcome} ({o})" for e, o in zip(episodes, outcomes, strict=True)
            )
        )
    return Verdict(
        6,
        CLAIMS[6],
        aggregate(per_seed),
        "per episode: handed over and back and reached the goal (a start where the monitor never engaged is "
        "unclear); a seed by the majority of its episodes",
        (Measure("monitored success rate", tuple(share), fmt=".2f"),),
        per_seed,
        tuple(details),
    )


def _not_run(n: int, why: str) -> Verdict:
    return Verdict(n, CLAIMS[n], NOT_RUN, "", note=why)


def all_findings(
    study: StudyData, deployments: dict[int, Sequence[Any]] | None, deploy_note: str = ""
) -> list[Verdict]:
    return [f(study) for f in (finding_1, finding_2, finding_3, finding_4, finding_5)] + [
        finding_6(deployments, deploy_note)
    ]


__all__ = ["AGAINST", "CLAIMS", "HELD", "NOT_HELD", "NOT_RUN", "SUPPORTS", "UNCLEAR", "all_findings"]
