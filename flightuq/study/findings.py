"""The paper's six findings ("Testing Results and Discussion") as pure functions of loaded run data.

Each returns a `Verdict`: the measured numbers over seeds, each seed's outcome (supports / against /
unclear, for the details) and the verdict from per-seed values: the bootstrap 95 % CI of their mean over
seeds against the rule's threshold in `verdicts.THRESHOLDS` (a CI straddling it, or under three seeds, is
inconclusive), with n and the noise floor (how far two seeds of Agent+0, one configuration, lie apart).
Agent+0 (lambda_e = 0) of the same seed is the reference wherever the paper compares with it; its extra
seeds (the study's replicates) widen the noise floor.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from flightuq.study.data import DIVERGING_LAMBDA, RunData, StudyData
from flightuq.study.statistics import hierarchical_bootstrap
from flightuq.study.verdicts import (
    AGAINST,
    HELD,
    INCONCLUSIVE,
    NOT_HELD,
    NOT_RUN,
    SUPPORTS,
    UNCLEAR,
    Evidence,
    Measure,
    Verdict,
    all_of,
    ci_status,
    combine,
    evidence,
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


def peak_step(run: RunData) -> float | None:
    """Step of the smoothed batch u_e's peak; None without u_e records."""
    steps, u_e = run.series("u_e")
    if len(u_e) < 3:
        return None
    return float(steps[int(np.argmax(smooth(u_e)))])


def peak_value(run: RunData) -> float | None:
    _, u_e = run.series("u_e")
    return float(np.max(smooth(u_e))) if len(u_e) >= 3 else None


def fall_time(run: RunData, level: float) -> tuple[float, bool] | None:
    """(the step after which the smoothed batch u_e stays at or below `level`, censored: it ends above it and
    the step is only a lower bound). Measured from step 0 against a level shared by the curves compared, so a
    curve that stays higher longer falls later: what the eye reads off Figure 1. A curve never above the
    level falls at its first record."""
    steps, u_e = run.series("u_e")
    if len(u_e) < 3:
        return None
    above = np.nonzero(smooth(u_e) > level)[0]
    if not above.size:
        return float(steps[0]), False
    if above[-1] == len(steps) - 1:
        return float(steps[-1]), True
    return float(steps[above[-1] + 1]), False


def common_level(runs: Sequence[RunData]) -> float | None:
    """Half the highest smoothed batch u_e of any of `runs` (one seed's agents): the level Figure 1's fall
    times are read at (finding 1)."""
    peaks = [p for p in (peak_value(r) for r in runs) if p is not None]
    return 0.5 * max(peaks) if peaks else None


# --------------------------------------------------------------------------------------------------
# 1. Earlier peak, faster decay (Figure 1)


def finding_1(study: StudyData) -> Verdict:
    agents = study.agents()
    ref = agents.get(0.0, {})
    details: list[str] = []
    level = {seed: common_level([a[seed] for a in agents.values() if seed in a]) for seed in study.seeds()}
    fall = {
        (lam, seed): fall_time(run, level[seed]) if level[seed] is not None else None
        for lam, runs in agents.items()
        for seed, run in runs.items()
    }
    peak = {(lam, seed): peak_step(run) for lam, runs in agents.items() for seed, run in runs.items()}
    measures: list[Measure] = []
    for lam in sorted(agents):
        measures.append(
            Measure(f"{agent_label(lam)} peak step", tuple(peak[(lam, s)] for s in agents[lam]), fmt=".0f")
        )
        measures.append(
            Measure(
                f"{agent_label(lam)} fall time (steps to stay below half the seed's highest peak)",
                tuple(f[0] if f else None for f in (fall[(lam, s)] for s in agents[lam])),
                fmt=".0f",
            )
        )
    log_ratio: dict[int, float] = {}
    shift: dict[int, float] = {}
    outcomes: dict[int, list[str]] = {}
    ratio = threshold("half_life_ratio")
    tol = threshold("peak_shift")
    for seed in sorted(ref):
        ratios, shifts = [], []
        r_fall, r_peak = fall[(0.0, seed)], peak[(0.0, seed)]
        for lam in sorted(x for x in agents if x > 0 and seed in agents[x]):
            a_fall, a_peak = fall[(lam, seed)], peak[(lam, seed)]
            if a_fall is None or r_fall is None or a_peak is None or r_peak is None:
                continue
            total = ref[seed].total_steps
            ratios.append(math.log(max(a_fall[0], 1.0) / max(r_fall[0], 1.0)))
            shifts.append((a_peak - r_peak) / total)
            said = _earlier_and_faster(shifts[-1], ratios[-1])
            outcomes.setdefault(seed, []).append(said)
            details.append(
                f"{agent_label(lam)} seed {seed}: peak at {a_peak:.0f}, falls below {level[seed]:.3g} at "
                f"{_steps(a_fall)} vs Agent+0 peak at {r_peak:.0f}, falls at {_steps(r_fall)}: {said}"
            )
        if ratios:
            log_ratio[seed], shift[seed] = float(np.mean(ratios)), float(np.mean(shifts))
    control = {s: fall[(0.0, s)] for s in ref}
    found = (
        evidence(
            "log(fall time / Agent+0's), mean over the lambda_e > 0 agents of a seed",
            log_ratio,
            math.log(ratio),
            supports_above=False,
            control={s: math.log(max(f[0], 1.0)) for s, f in control.items() if f is not None},
            fmt="+.2f",
        ),
        evidence(
            "peak step - Agent+0's, as a share of the run",
            shift,
            -tol,
            supports_above=False,
            control={s: p / ref[s].total_steps for s in ref if (p := peak[(0.0, s)]) is not None},
            fmt="+.3f",
        ),
    )
    return _over_agents(
        1,
        f"mean over seeds of log(fall time / Agent+0's) < log {ratio} (fall time: the step after which the "
        f"smoothed batch u_e stays below half of the highest peak any agent of that seed reaches) and of the "
        f"peak's lead < -{tol:.0%} of the run, each by its 95 % CI",
        measures,
        outcomes,
        details,
        found,
    )


def _earlier_and_faster(shift: float, log_ratio: float) -> str:
    """One agent and seed against Agent+0, for the details (the verdict reads the CIs)."""
    earlier = three_way(shift, shift <= -threshold("peak_shift"), shift >= threshold("peak_shift"))
    r = math.log(threshold("half_life_ratio"))
    faster = three_way(log_ratio, log_ratio <= r, log_ratio >= -r)
    if AGAINST in (earlier, faster):
        return AGAINST
    return SUPPORTS if earlier == faster == SUPPORTS else UNCLEAR


def _steps(f: tuple[float, bool]) -> str:
    return f"{'>' if f[1] else ''}{f[0]:.0f}"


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
    relative: dict[int, float] = {}
    for seed in sorted(set(r3) & set(r0)):
        a, b = r3[seed], r0[seed]
        if a is None or b is None:
            details.append(f"seed {seed}: a field snapshot is missing")
            continue
        # The claim is a reduction to 19 % against 37 %: a faster-growing u_e is not a faster decay.
        per_seed[seed] = three_way(a / b, a < 1 and a <= factor * b, a >= 1 or a >= b)
        relative[seed] = math.log(a / b)
        rose = " (u_e rose between the snapshots for both)" if min(a, b) >= 1 else ""
        details.append(
            f"seed {seed}: Agent-3 {a:.1%}, Agent+0 {b:.1%} of the step-{first} value{rose}: {per_seed[seed]}"
        )
    logs0 = {s: math.log(v) for s, v in r0.items() if v is not None and v > 0}
    found = (
        evidence(
            "Agent-3's u_e ratio",
            {s: r3[s] for s in relative},
            1.0,
            supports_above=False,
            control={s: v for s, v in r0.items() if v is not None},
            fmt=".3f",
        ),
        evidence(
            "log(Agent-3's ratio / Agent+0's)",
            relative,
            math.log(factor),
            supports_above=False,
            control=logs0,
            fmt="+.2f",
        ),
    )
    return Verdict(
        2,
        CLAIMS[2],
        all_of(found) if relative else INCONCLUSIVE,
        f"mean over seeds of Agent-3's ratio u_e({second})/u_e({first}) below 1 (a reduction) and of "
        f"log(Agent-3's ratio / Agent+0's) below log {factor}, each by its 95 % CI (above: did not hold)",
        (
            Measure("Agent-3 u_e ratio", tuple(v for v in r3.values() if v is not None), paper=0.19),
            Measure("Agent+0 u_e ratio", tuple(v for v in r0.values() if v is not None), paper=0.37),
        ),
        per_seed,
        tuple(details),
        "" if per_seed else "field snapshots missing",
        tuple(e for e in found if e is not None),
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
    gains: dict[int, list[float]] = {}
    for lam in sorted(agents):
        values = [c for (l2, _), c in corr.items() if l2 == lam and c is not None]
        measures.append(
            Measure(f"{agent_label(lam)} corr(u_e, drop)", tuple(c[0] for c in values), fmt=".2f")
        )
        measures.append(
            Measure(f"{agent_label(lam)} corr(goal proximity, drop)", tuple(c[1] for c in values), fmt=".2f")
        )
    paired = 0  # lambda_e > 0 agent-seeds with both correlations (the note's count where none fell)
    for lam in sorted(x for x in agents if x > 0):
        for seed in agents[lam]:
            a, r = corr[(lam, seed)], corr.get((0.0, seed))
            paired += a is not None and r is not None
            ratio = field_ratio(agents[lam][seed], first, second)
            if a is None or r is None or ratio is None or ratio >= threshold("reduction_needed"):
                outcome = UNCLEAR
            else:
                d = a[0] - r[0]
                gains.setdefault(seed, []).append(d)
                outcome = three_way(d, d >= gain, d <= 0)
            outcomes.setdefault(seed, []).append(outcome)
            rose = f" (its field-mean u_e rose, x{ratio:.2f})" if ratio is not None and ratio >= 1 else ""
            details.append(
                f"{agent_label(lam)} seed {seed}: corr(u_e, drop) {_c(a, 0)} vs Agent+0 {_c(r, 0)}; "
                f"corr(goal proximity, drop) {_c(a, 1)} vs {_c(r, 1)}{rose}: {outcome}"
            )
    found = (
        evidence(
            "corr(u_e, drop) - Agent+0's, mean over the seed's agents whose u_e fell",
            {s: float(np.mean(g)) for s, g in gains.items()},
            gain,
            supports_above=True,
            control={s: c[0] for (lam, s), c in corr.items() if lam == 0.0 and c is not None},
            fmt="+.2f",
        ),
    )
    return _over_agents(
        3,
        f"mean over seeds of Spearman corr(u_e({first}), u_e({first}) - u_e({second})) over the field's cells "
        f"minus Agent+0's, over the agents whose field-mean u_e fell, above {gain} by its 95 % CI",
        measures,
        outcomes,
        details,
        found,
        missing=(
            f"the field-mean u_e of no lambda_e > 0 agent fell from step {first} to {second} (0 of {paired} "
            "agent-seeds): there is no reduction whose place to compare"
            if paired
            else ""
        ),
    )


def _over_agents(
    n: int,
    criterion: str,
    measures: list[Measure],
    outcomes: dict[int, list[str]],
    details: list[str],
    found: Sequence[Evidence | None],
    missing: str = "",
) -> Verdict:
    """The verdict of a finding judged on per-seed values (`found`); each seed's agents' outcomes are the
    details. `missing`: why there are no per-seed values, where the default reason (no pair) is wrong."""
    per_seed = {seed: combine(o) for seed, o in sorted(outcomes.items())}
    shown = tuple(e for e in found if e is not None)
    return Verdict(
        n,
        CLAIMS[n],
        all_of(found) if shown else INCONCLUSIVE,
        criterion,
        tuple(measures),
        per_seed,
        tuple(details),
        "" if shown else missing or "needs Agent+0 and a lambda_e > 0 agent of the same seed",
        shown,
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
    worst: dict[int, float] = {}
    spreads: dict[int, float] = {}
    episodes = 0
    for seed in study.seeds():
        runs = [agents[lam][seed] for lam in sorted(agents) if seed in agents[lam]]
        finals = [final_summary(r) for r in runs]
        if len(runs) < 2:
            details.append(
                f"seed {seed}: {agent_label(runs[0].lambda_e)} only (a replicate): nothing to compare"
            )
            continue
        if any(f is None for f in finals):
            details.append(f"seed {seed}: no final evaluation for every agent")
            continue
        decayed = all(_decayed(r) for r in runs)
        success = [float(f["success_rate"]) for f in finals]
        decisions = [float(f.get("mean_decisions", np.nan)) for f in finals]
        episodes = max(episodes, min(int(f.get("episodes", 1)) for f in finals))
        successes.extend(success)
        spread = max(success) - min(success)
        dec_spread = (max(decisions) - min(decisions)) / max(np.mean(decisions), 1e-9)
        alike = threshold("alike_success")
        if decayed:
            worst[seed], spreads[seed] = min(success), max(spread, dec_spread)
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
    control = {
        s: float(f["success_rate"])
        for s, r in agents.get(0.0, {}).items()
        if (f := final_summary(r)) is not None
    }
    found = (
        evidence(
            "lowest final success of a seed's agents",
            worst,
            threshold("success"),
            supports_above=True,
            control=control,
            episodes=episodes,
            fmt=".2f",
        ),
        evidence(
            "largest spread of a seed's agents (success points, or mean decisions relative)",
            spreads,
            threshold("alike_success"),
            supports_above=False,
            episodes=episodes,
            fmt=".2f",
        ),
    )
    shown = tuple(e for e in found if e is not None)
    return Verdict(
        4,
        CLAIMS[4],
        all_of(found) if shown else INCONCLUSIVE,
        f"over the seeds whose lambda_e decayed to <= {threshold('decayed'):.0%} of its start: the mean of each "
        f"seed's lowest final kinematic success above {threshold('success'):.0%} and of its agents' spread (success "
        f"points, mean decisions relative) below {threshold('alike_success'):.0%}, each by its 95 % CI",
        (Measure("final success rate (all agents)", tuple(successes), fmt=".2f"),),
        per_seed,
        tuple(details),
        "" if shown else "no seed with a final evaluation of every agent after lambda_e decayed",
        shown,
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
    control = {r.seed: float(r.failed) for r in study.agents().get(0.0, {}).values()}
    found = evidence(
        "share of lambda_e = 1 runs that diverged or ran away",
        {r.seed: float(r.failed) for r in runs},
        threshold("often"),
        supports_above=True,
        control=control,
        fmt=".2f",
    )
    details = tuple(f"seed {r.seed}: {_failure(r)}" for r in runs)
    if control:
        details += (f"Agent+0 (the control): {sum(control.values()):.0f} of {len(control)} runs failed",)
    return Verdict(
        5,
        CLAIMS[5],
        found.says if found is not None else INCONCLUSIVE,
        f"the share of runs that diverge (NaN guard) or run away (mean Q out of the returns' range) above "
        f"{threshold('often'):.0%} by its 95 % CI (below: did not hold)",
        (Measure("share diverged or runaway", (share,), fmt=".2f"),),
        per_seed,
        details,
        evidence=(found,) if found is not None else (),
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
    """SUPPORTS: handed to the heuristic, back to the policy, and reached the goal; AGAINST: handed over,
    then missed the goal or never handed back; UNCLEAR: the monitor never engaged on this start (whatever the
    policy then did: the claim is about the engaged episodes; `finding_6` counts failures without it)."""
    controllers = list(episode.controller[:-1]) if len(episode.controller) > 1 else list(episode.controller)
    away = [i for i, c in enumerate(controllers) if c != policy]
    if not away:
        return UNCLEAR
    if episode.outcome != "success":
        return AGAINST
    returned = any(c == policy for c in controllers[away[0] :])
    return SUPPORTS if returned else AGAINST


def finding_6(deployments: dict[int, Sequence[Any]] | None, reason: str = "") -> Verdict:
    """`deployments`: seed -> the monitored episodes of that seed's deployed agent."""
    if not deployments:
        return _not_run(6, reason or "no deployment was flown")
    per_seed, details, share = {}, [], []
    groups: list[np.ndarray] = []
    for seed, episodes in sorted(deployments.items()):
        outcomes = [episode_outcome(e) for e in episodes]
        per_seed[seed] = combine(outcomes)
        share.append(np.mean([e.outcome == "success" for e in episodes]))
        engaged = [o == SUPPORTS for o in outcomes if o != UNCLEAR]
        if engaged:
            groups.append(np.asarray(engaged, dtype=float))
        details.append(
            f"seed {seed}: "
            + ", ".join(
                f"episode {e.index} {e.outcome} ({o})" for e, o in zip(episodes, outcomes, strict=True)
            )
        )
    found = None
    if groups:
        interval = hierarchical_bootstrap(groups)
        majority = threshold("majority")
        found = Evidence(
            "share of the engaged episodes handed over, back and reaching the goal",
            interval,
            majority,
            True,
            ci_status(interval, majority, True),
            fmt=".2f",
            episodes=max(1, round(interval.n / max(1, interval.agents))),
        )
    return Verdict(
        6,
        CLAIMS[6],
        found.says if found is not None else INCONCLUSIVE,
        "per episode where the monitor engaged: handed over and back and reached the goal; the share over seeds x "
        f"episodes (hierarchical bootstrap) above {threshold('majority'):.2f} by its 95 % CI",
        (Measure("monitored success rate", tuple(share), fmt=".2f"),),
        per_seed,
        tuple(details),
        "" if found is not None else _never_engaged(deployments),
        (found,) if found is not None else (),
    )


def _never_engaged(deployments: dict[int, Sequence[Any]]) -> str:
    episodes = [e for seed_episodes in deployments.values() for e in seed_episodes]
    failed = sum(e.outcome != "success" for e in episodes)
    per_seed = {len(e) for e in deployments.values()}
    seeds = f"{len(deployments)} seed{'s' if len(deployments) != 1 else ''}"
    each = f"{seeds} x {per_seed.pop()}" if len(per_seed) == 1 else seeds
    return f"the monitor engaged on none of {len(episodes)} episodes ({each})" + (
        f"; {failed} of them failed with the policy flying" if failed else ""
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
