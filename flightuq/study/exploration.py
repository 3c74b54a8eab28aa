"""The exploration study (`flightuq explore`, docs/exploration.md): does the epistemic bonus
lambda_e u_e simplify reward design, i.e. let an agent learn a task whose heading shaping is removed?

Measures of one run, each a pure function of its evaluations (`evals.jsonl`) or its replay buffer:
    steps to the first success   the first evaluation with any success
    steps to 90 % success        the first of CONSECUTIVE evaluations in a row at >= SUCCESS_TARGET (one lucky
                                 evaluation of 20 episodes is not a learned task: a probe touched 90 % once
                                 and collapsed to 0 %; decided before the full run)
    steps to sustained 90 %      the first from which every later evaluation is >= SUCCESS_TARGET too
                                 (reported beside it, not a verdict input)
    final success                the last evaluation's success rate
    coverage                     the share of COVERAGE_CELL_DEG cells of the study's lat/lon box holding at
                                 least one state of the buffer (at a third of the budget and at the end)
    runaway                      the trainer's flag (`runaway.json`, or its bound applied to the metrics)
A step count that was never reached is None ("not reached within the run": censored at the budget), never
a number standing for it.

Verdicts (thresholds fixed before the full study was run; the CI rule added after the first full run, to
say what its seeds can and cannot tell):
    per (distance, lambda_e > 0, target rule), seed s paired with lambda_e = 0's seed s of the same rule:
        steps     log(steps to 90 % with the bonus / without), "not reached" counted at the budget (a
                  seed where neither arm reached it is left out: it cannot tell); the bootstrap 95 % CI
                  of its mean over seeds: "helped" when wholly below log SPEEDUP (a
                  quarter fewer steps), "hurt" when wholly above -log SPEEDUP, "no effect" when wholly
                  between, "inconclusive" when it straddles a margin or rests on under three seeds
        area      the success area's difference (mean success over the run's evaluations), the same rule
                  with the margin AREA_MARGIN: the second measure, beside the first
    per distance: "helped" if some cell there helped and none hurt, "hurt" if some hurt and none helped,
        "mixed" if both, "inconclusive" if any cell is and none helped or hurt, else "no effect"
    overall: the claim "held" if the bonus helped at a majority of distances and hurt (or was mixed) at
        none; "not held" if every distance is "no effect" or "hurt"; else "inconclusive"
    noise floor: per distance and rule, how far two lambda_e = 0 seeds (replicates included) lie apart
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.geodesy import forward, wrap_deg
from flightuq.run_files import BUFFER_FILE
from flightuq.study.statistics import ABOVE, BELOW, Interval, ci_verdict, seed_interval

# ---- thresholds (fixed before the full run; docs/exploration.md says if any changed, and why)
SUCCESS_TARGET = 0.9  # "steps to 90 % success"
CONSECUTIVE = 2  # evaluations in a row at the target that count as reaching it
SPEEDUP = 0.75  # faster: <= 0.75x lambda_e = 0's steps to the target (a quarter fewer, over the eval spacing)
MAJORITY = 0.5  # the claim holds where the bonus helped at strictly more than half of the distances
# The success area's margin: a difference of the mean evaluation success over the run by less than 5 points
# is no effect (an evaluation of 20 episodes moves in steps of 5 points).
AREA_MARGIN = 0.05
# Coverage grid: 0.05 deg (5.6 km) cells, about five decisions of flight across, over the box an agent can
# reach and still matter: 1.5 deg either side of the route, from just past the goal line to just east of
# the start.
COVERAGE_CELL_DEG = 0.05
COVERAGE_LAT_DEG = (-1.5, 1.5)
COVERAGE_PAST_GOAL_DEG = 0.25
COVERAGE_EAST_DEG = 3.25

HELPED, HURT, NO_EFFECT, MIXED, INCONCLUSIVE = "helped", "hurt", "no effect", "mixed", "inconclusive"
FASTER, SLOWER, SAME = "faster", "slower", "same"
CLAIM_HELD, CLAIM_NOT_HELD, CLAIM_INCONCLUSIVE = "held", "not held", "inconclusive"


# ---- evaluation measures


def first_step_at(evals: Sequence[Mapping[str, Any]], rate: float, *, strictly: bool = False) -> int | None:
    """Step of the first evaluation whose success rate is >= `rate` (> with `strictly`); None if none."""
    for rec in sorted(evals, key=lambda r: r["step"]):
        value = rec.get("success_rate")
        if value is not None and (value > rate if strictly else value >= rate):
            return int(rec["step"])
    return None


def steps_to_first_success(evals: Sequence[Mapping[str, Any]]) -> int | None:
    return first_step_at(evals, 0.0, strictly=True)


def steps_to_target(
    evals: Sequence[Mapping[str, Any]], target: float = SUCCESS_TARGET, consecutive: int = CONSECUTIVE
) -> int | None:
    """Step of the first of `consecutive` evaluations in a row at >= `target`; None if never."""
    run: list[int] = []
    for rec in sorted(evals, key=lambda r: r["step"]):
        value = rec.get("success_rate")
        run = [*run, int(rec["step"])] if value is not None and value >= target else []
        if len(run) >= consecutive:
            return run[0]
    return None


def steps_to_sustained(
    evaluations: Sequence[Mapping[str, Any]], target: float = SUCCESS_TARGET
) -> int | None:
    """Step of the first evaluation from which every later one is >= `target` too; None if the last is below.
    Reported beside steps to the target (not a verdict input): a curve that touches 90 % once and collapses
    is told apart from one that stays."""
    found = None
    for rec in sorted(evaluations, key=lambda r: r["step"]):
        value = rec.get("success_rate")
        if value is not None and value >= target:
            found = int(rec["step"]) if found is None else found
        else:
            found = None
    return found


def final_success(evals: Sequence[Mapping[str, Any]]) -> float | None:
    """The last evaluation's success rate (None without evaluations)."""
    if not evals:
        return None
    return max(evals, key=lambda r: r["step"]).get("success_rate")


def success_curve(evals: Sequence[Mapping[str, Any]]) -> tuple[tuple[int, ...], tuple[float, ...]]:
    pairs = sorted(
        (int(r["step"]), float(r["success_rate"])) for r in evals if r.get("success_rate") is not None
    )
    return tuple(s for s, _ in pairs), tuple(v for _, v in pairs)


def success_area(
    evals: Sequence[Mapping[str, Any]], interval: int, budget: int, stopped: bool
) -> float | None:
    """The area under the success curve as a share of its most: the mean success over the nominal
    evaluation steps interval, 2 interval, ... up to the budget. A run stopped as a runaway (`stopped`)
    counts 0 at the evaluations it did not reach (its agent is not one to keep); an unfinished run is
    averaged over the evaluations it has. None without evaluations."""
    if interval <= 0 or budget < interval:
        return None
    by_step = {int(r["step"]): float(r["success_rate"]) for r in evals if r.get("success_rate") is not None}
    if not by_step:
        return None
    due = range(interval, budget + 1, interval)
    values = [by_step.get(s, 0.0) for s in due] if stopped else list(by_step.values())
    return float(np.mean(values))


# ---- coverage


def positions_from_observations(
    obs: np.ndarray, detector_lat: float, detector_lon: float, distance_scale_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of the aircraft behind observations (rows of `flightuq.task.observation`'s layout, the
    first detector's columns 5-7).

    The buffer keeps observations, not positions. The heading (columns 0-1) plus the detector's relative
    bearing (6-7) give the azimuth alpha from the aircraft to the detector; the aircraft lies `distance`
    (column 5) from the detector along the geodesic leaving it at the back-azimuth. On WGS84 that
    back-azimuth is alpha + 180 deg only up to the meridians' convergence (hundredths of a degree here), so
    one correction: fly the guess, read the azimuth back to the detector on arrival, turn the start by the
    miss and fly again (the miss is then far below a metre)."""
    obs = np.asarray(obs, dtype=np.float64)
    heading = np.degrees(np.arctan2(obs[:, 0], obs[:, 1]))
    relative = np.degrees(np.arctan2(obs[:, 6], obs[:, 7]))
    to_detector = wrap_deg(heading + relative)
    distance = obs[:, 5] * distance_scale_m
    n = len(obs)
    lat0, lon0 = np.full(n, float(detector_lat)), np.full(n, float(detector_lon))
    start = wrap_deg(to_detector + 180.0)
    _, _, arrival = forward(lat0, lon0, start, distance)
    # arrival + 180 is the azimuth from the guessed point back to the detector; it should be `to_detector`.
    start = wrap_deg(start + wrap_deg(to_detector - wrap_deg(arrival + 180.0)))
    lat, lon, _ = forward(lat0, lon0, start, distance)
    return lat, lon


def coverage_edges(goal_lon_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat edges, lon edges) of the coverage grid for a goal line at `goal_lon_deg` (west of the start)."""

    def edges(lo: float, hi: float) -> np.ndarray:
        return np.linspace(lo, hi, round((hi - lo) / COVERAGE_CELL_DEG) + 1)

    return edges(*COVERAGE_LAT_DEG), edges(goal_lon_deg - COVERAGE_PAST_GOAL_DEG, COVERAGE_EAST_DEG)


def coverage_counts(lat: np.ndarray, lon: np.ndarray, goal_lon_deg: float) -> np.ndarray:
    """States per cell, shape (n_lat, n_lon); states outside the box are not counted."""
    lat_edges, lon_edges = coverage_edges(goal_lon_deg)
    counts, _, _ = np.histogram2d(lat, lon, bins=(lat_edges, lon_edges))
    return counts


def coverage_fraction(counts: np.ndarray) -> float:
    return float(np.count_nonzero(counts) / counts.size)


# ---- verdicts


def compare_seed(with_bonus: int | None, without: int | None, speedup: float = SPEEDUP) -> str:
    """One seed's steps to the target with the bonus against without (None: not reached): FASTER, SLOWER or
    SAME, for the per-seed table (the cell's verdict reads the CI of `log_step_ratio`)."""
    if with_bonus is None and without is None:
        return SAME
    if without is None:
        return FASTER
    if with_bonus is None:
        return SLOWER
    if with_bonus <= speedup * without:
        return FASTER
    if without <= speedup * with_bonus:
        return SLOWER
    return SAME


def log_step_ratio(with_bonus: int | None, without: int | None, budget: int) -> float:
    """log(steps to the target with the bonus / without), "not reached" counted at the budget (a bound: the
    ratio is then only a bound on the true one, in the direction of the run that did not reach it)."""
    a = budget if with_bonus is None else with_bonus
    b = budget if without is None else without
    return math.log(max(a, 1) / max(b, 1))


def equivalence_verdict(interval: Interval, margin: float, higher_helps: bool) -> str:
    """HELPED / HURT when the CI lies wholly past the margin on one side, NO_EFFECT when it lies wholly
    inside (-margin, margin), INCONCLUSIVE otherwise (it straddles a margin) or under MIN_SEEDS seeds."""
    if not interval.from_enough_seeds:
        return INCONCLUSIVE
    above, below = (HELPED, HURT) if higher_helps else (HURT, HELPED)
    if ci_verdict(interval, margin) == ABOVE:
        return above
    if ci_verdict(interval, -margin) == BELOW:
        return below
    if interval.low > -margin and interval.high < margin:
        return NO_EFFECT
    return INCONCLUSIVE


@dataclass(frozen=True)
class CellVerdict:
    """lambda_e > 0 against lambda_e = 0 at one goal distance and target rule, seed by seed."""

    distance_deg: float
    lambda_e: float
    rule: str
    status: str
    # seed -> (steps to the target with the bonus, without; None = not reached) and what the seed says
    per_seed: dict[int, tuple[int | None, int | None, str]] = field(default_factory=dict)
    steps_ci: Interval | None = None  # mean over seeds of log_step_ratio
    area_ci: Interval | None = None  # mean over seeds of the success area's difference
    area_status: str = NO_EFFECT
    episodes: int = 0  # evaluation episodes behind each seed's curve (its evaluations x their episodes)

    @property
    def faster(self) -> int:
        return sum(v[2] == FASTER for v in self.per_seed.values())

    @property
    def slower(self) -> int:
        return sum(v[2] == SLOWER for v in self.per_seed.values())


def cell_verdict(
    distance_deg: float,
    lambda_e: float,
    rule: str,
    pairs: Mapping[int, tuple[int | None, int | None]],
    speedup: float = SPEEDUP,
    *,
    budget: int | None = None,
    areas: Mapping[int, tuple[float | None, float | None]] | None = None,
    episodes: int = 0,
) -> CellVerdict:
    """`pairs`: seed -> (steps to the target with the bonus, without); `areas`: seed -> (success area with,
    without). The status: `equivalence_verdict` of the bootstrap CI over seeds of the mean
    `log_step_ratio` against log(1 / speedup); the area's against AREA_MARGIN beside it."""
    per_seed = {s: (a, b, compare_seed(a, b, speedup)) for s, (a, b) in sorted(pairs.items())}
    if not per_seed:
        return CellVerdict(distance_deg, lambda_e, rule, INCONCLUSIVE, per_seed)
    top = budget or max([v for p in pairs.values() for v in p if v is not None] or [1])
    # A seed where neither arm reached the target says nothing about the ratio (both censored): left out.
    told = [log_step_ratio(a, b, top) for a, b, _ in per_seed.values() if a is not None or b is not None]
    steps_ci = seed_interval(told, episodes=max(1, episodes)) if told else None
    status = (
        equivalence_verdict(steps_ci, -math.log(speedup), higher_helps=False)
        if steps_ci is not None
        else INCONCLUSIVE
    )
    diffs = [a - b for a, b in (areas or {}).values() if a is not None and b is not None]
    area_ci = seed_interval(diffs, episodes=max(1, episodes)) if diffs else None
    area_status = (
        equivalence_verdict(area_ci, AREA_MARGIN, higher_helps=True) if area_ci is not None else INCONCLUSIVE
    )
    return CellVerdict(
        distance_deg, lambda_e, rule, status, per_seed, steps_ci, area_ci, area_status, episodes
    )


def distance_verdict(cells: Iterable[CellVerdict]) -> str:
    statuses = {c.status for c in cells}
    if HELPED in statuses and HURT in statuses:
        return MIXED
    if HELPED in statuses:
        return HELPED
    if HURT in statuses:
        return HURT
    if INCONCLUSIVE in statuses or not statuses:
        return INCONCLUSIVE
    return NO_EFFECT


def overall_verdict(by_distance: Mapping[float, str]) -> str:
    """The claim "the bonus simplifies reward design" from the per-distance verdicts (module docstring)."""
    helped = sum(v == HELPED for v in by_distance.values())
    harmed = sum(v in (HURT, MIXED) for v in by_distance.values())
    if by_distance and helped > MAJORITY * len(by_distance) and harmed == 0:
        return CLAIM_HELD
    if by_distance and all(v in (NO_EFFECT, HURT) for v in by_distance.values()):
        return CLAIM_NOT_HELD
    return CLAIM_INCONCLUSIVE


# ---- one run's measures (from its folder) and the study's verdicts


@dataclass(frozen=True)
class RunMeasures:
    key: str
    scenario: str
    distance_deg: float  # start to goal line, degrees of longitude
    goal_lon_deg: float
    lambda_e: float
    rule: str
    seed: int
    budget: int  # the planned total_steps
    steps_done: int
    first_success: int | None
    to_target: int | None
    sustained: int | None  # steps to 90 % that held to the end (reported, not a verdict input)
    final_success: float | None
    runaway: bool
    runaway_step: int | None
    eval_steps: tuple[int, ...]
    eval_success: tuple[float, ...]
    coverage_third: float | None  # coverage of the first budget // 3 transitions
    coverage_final: float | None  # coverage of the whole buffer read
    buffer_steps: int  # transitions in that buffer (0: none found)
    success_area: float | None = None  # mean success over the nominal evaluation steps (`success_area`)
    eval_episodes: int = 0  # episodes per evaluation

    @property
    def third(self) -> int:
        return self.budget // 3


def read_observations(folder: Path) -> np.ndarray | None:
    """The observations of a run's final buffer, else of its newest checkpoint's (a run stopped as a
    runaway has no final one), oldest first; None if neither is there. No torch needed."""
    from flightuq.agent.buffer import ReplayBuffer
    from flightuq.agent.checkpoint import checkpoint_paths

    path = folder / BUFFER_FILE
    if not path.is_file():
        found = checkpoint_paths(folder)
        if not found:
            return None
        path = found[0][2]
    return ReplayBuffer.load(path).chronological("observations")


def measure_run(run: Any, observations: np.ndarray | None) -> RunMeasures:
    """The measures of a `flightuq.study.data.RunData`; `observations`: its buffer's
    (`read_observations`), for the coverage."""
    from flightuq.run_files import parse_run_scenario

    scenario = parse_run_scenario(run.scenario, run.key)
    goal = scenario.goal.at_deg
    start_lon = sum(scenario.start.lon_deg) / 2
    detector = scenario.detectors[0]
    third = run.total_steps // 3
    cov_third = cov_final = None
    obs = observations
    n = 0 if obs is None else len(obs)
    if obs is not None and n:
        lat, lon = positions_from_observations(
            obs, detector.lat_deg, detector.lon_deg, scenario.observation.distance_scale_m
        )
        cov_final = coverage_fraction(coverage_counts(lat, lon, goal))
        if n >= third:
            cov_third = coverage_fraction(coverage_counts(lat[:third], lon[:third], goal))
    evals = run.nominal_evals()  # every seed's evaluations at the same nominal steps
    steps, success = success_curve(evals)
    return RunMeasures(
        key=run.key,
        scenario=scenario.name,
        distance_deg=round(abs(start_lon - goal), 6),
        goal_lon_deg=goal,
        lambda_e=run.lambda_e,
        rule=run.target_rule,
        seed=run.seed,
        budget=run.total_steps,
        steps_done=run.steps_done,
        first_success=steps_to_first_success(evals),
        to_target=steps_to_target(evals),
        sustained=steps_to_sustained(evals),
        final_success=final_success(evals),
        runaway=run.runaway is not None,
        runaway_step=None if run.runaway is None else int(run.runaway["step"]),
        eval_steps=steps,
        eval_success=success,
        coverage_third=cov_third,
        coverage_final=cov_final,
        buffer_steps=n,
        success_area=success_area(evals, run.eval_interval, run.total_steps, run.runaway is not None),
        eval_episodes=int(run.train_config.eval_episodes),
    )


@dataclass(frozen=True)
class NoiseFloor:
    """How far two runs of the control configuration (lambda_e = 0, one distance and rule) lie apart: the
    largest |log ratio| of their steps to the target and difference of their success areas over pairs of its
    seeds (replicates included). As in the cells, "not reached" counts at the budget and a pair where
    neither seed reached the target tells nothing: where no seed reached it, log_steps is None, not 0."""

    distance_deg: float
    rule: str
    seeds: int
    log_steps: float | None
    area: float | None


@dataclass(frozen=True)
class StudyVerdicts:
    cells: tuple[CellVerdict, ...]
    by_distance: dict[float, str]
    overall: str
    unpaired: tuple[
        str, ...
    ]  # runs with the bonus that have no lambda_e = 0 partner (same distance, rule, seed)
    noise: tuple[NoiseFloor, ...] = ()


def noise_floors(measures: Sequence[RunMeasures]) -> tuple[NoiseFloor, ...]:
    groups: dict[tuple[float, str], list[RunMeasures]] = {}
    for m in measures:
        if m.lambda_e == 0.0:
            groups.setdefault((m.distance_deg, m.rule), []).append(m)
    out = []
    for (d, rule), runs in sorted(groups.items()):
        budget = max(m.budget for m in runs)
        logs = [math.log(max(budget if m.to_target is None else m.to_target, 1)) for m in runs]
        areas = [m.success_area for m in runs if m.success_area is not None]
        reached = any(m.to_target is not None for m in runs)
        out.append(
            NoiseFloor(
                d,
                rule,
                len(runs),
                max(logs) - min(logs) if len(logs) >= 2 and reached else None,
                max(areas) - min(areas) if len(areas) >= 2 else None,
            )
        )
    return tuple(out)


def study_verdicts(measures: Sequence[RunMeasures]) -> StudyVerdicts:
    """Every (distance, lambda_e > 0, rule) cell against lambda_e = 0, then per distance and overall. A
    lambda_e = 0 seed without a lambda_e > 0 partner (a replicate of the control) only widens the noise
    floor."""
    base = {(m.distance_deg, m.rule, m.seed): m for m in measures if m.lambda_e == 0.0}
    grouped: dict[tuple[float, float, str], dict[int, tuple[RunMeasures, RunMeasures]]] = {}
    unpaired = []
    for m in measures:
        if m.lambda_e == 0.0:
            continue
        partner = base.get((m.distance_deg, m.rule, m.seed))
        if partner is None:
            unpaired.append(m.key)
            continue
        grouped.setdefault((m.distance_deg, m.lambda_e, m.rule), {})[m.seed] = (m, partner)
    cells = tuple(
        cell_verdict(
            d,
            lam,
            rule,
            {s: (a.to_target, b.to_target) for s, (a, b) in pairs.items()},
            budget=max(max(a.budget, b.budget) for a, b in pairs.values()),
            areas={s: (a.success_area, b.success_area) for s, (a, b) in pairs.items()},
            episodes=min(len(a.eval_steps) * a.eval_episodes for a, _ in pairs.values()),
        )
        for (d, lam, rule), pairs in sorted(grouped.items())
    )
    by_distance = {
        d: distance_verdict(c for c in cells if c.distance_deg == d)
        for d in sorted({c.distance_deg for c in cells})
    }
    return StudyVerdicts(
        cells, by_distance, overall_verdict(by_distance), tuple(unpaired), noise_floors(measures)
    )


def median_steps(values: Iterable[int | None]) -> float:
    """Median of step counts with "not reached" as +inf (so a median of mostly-censored seeds is inf)."""
    xs = [math.inf if v is None else float(v) for v in values]
    return float(np.median(xs)) if xs else math.nan
