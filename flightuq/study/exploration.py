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

Verdicts, with every threshold fixed here before the full study was run:
    per (distance, lambda_e > 0, target rule), seed s against lambda_e = 0's seed s of the same rule:
        faster   lambda_e > 0 reaches 90 % in <= SPEEDUP x the steps of lambda_e = 0, or reaches it where
                 lambda_e = 0 does not
        slower   the reverse (lambda_e = 0 reaches it in <= SPEEDUP x the steps, or alone)
        "helped" when faster on a majority (more than half) of the seeds compared, "hurt" when slower on a
        majority, else "no effect"
    per distance: "helped" if some cell there helped and none hurt, "hurt" if some hurt and none helped,
        "mixed" if both, else "no effect"
    overall: the claim "held" if the bonus helped at a majority of distances and hurt (or was mixed) at
        none; "not held" if it helped at none; else "inconclusive"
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

# ---- thresholds (fixed before the full run; docs/exploration.md says if any changed, and why)
SUCCESS_TARGET = 0.9  # "steps to 90 % success"
CONSECUTIVE = 2  # evaluations in a row at the target that count as reaching it
SPEEDUP = 0.75  # faster: <= 0.75x lambda_e = 0's steps to the target (a quarter fewer, over the eval spacing)
MAJORITY = 0.5  # a cell's verdict needs strictly more than half of its seeds
# Coverage grid: 0.05 deg (5.6 km) cells, about five decisions of flight across, over the box an agent can
# reach and still matter: 1.5 deg either side of the route, from just past the goal line to just east of
# the start.
COVERAGE_CELL_DEG = 0.05
COVERAGE_LAT_DEG = (-1.5, 1.5)
COVERAGE_PAST_GOAL_DEG = 0.25
COVERAGE_EAST_DEG = 3.25

HELPED, HURT, NO_EFFECT, MIXED = "helped", "hurt", "no effect", "mixed"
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
    SAME (module docstring)."""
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


@dataclass(frozen=True)
class CellVerdict:
    """lambda_e > 0 against lambda_e = 0 at one goal distance and target rule, seed by seed."""

    distance_deg: float
    lambda_e: float
    rule: str
    status: str
    # seed -> (steps to the target with the bonus, without; None = not reached) and what the seed says
    per_seed: dict[int, tuple[int | None, int | None, str]] = field(default_factory=dict)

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
) -> CellVerdict:
    """`pairs`: seed -> (steps to the target with the bonus, without)."""
    per_seed = {s: (a, b, compare_seed(a, b, speedup)) for s, (a, b) in sorted(pairs.items())}
    n = len(per_seed)
    faster = sum(v[2] == FASTER for v in per_seed.values())
    slower = sum(v[2] == SLOWER for v in per_seed.values())
    status = HELPED if faster > MAJORITY * n else HURT if slower > MAJORITY * n else NO_EFFECT
    return CellVerdict(distance_deg, lambda_e, rule, status if n else NO_EFFECT, per_seed)


def distance_verdict(cells: Iterable[CellVerdict]) -> str:
    statuses = {c.status for c in cells}
    if HELPED in statuses and HURT in statuses:
        return MIXED
    if HELPED in statuses:
        return HELPED
    if HURT in statuses:
        return HURT
    return NO_EFFECT


def overall_verdict(by_distance: Mapping[float, str]) -> str:
    """The claim "the bonus simplifies reward design" from the per-distance verdicts (module docstring)."""
    helped = sum(v == HELPED for v in by_distance.values())
    harmed = sum(v in (HURT, MIXED) for v in by_distance.values())
    if by_distance and helped > MAJORITY * len(by_distance) and harmed == 0:
        return CLAIM_HELD
    if helped == 0:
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


def measure_run(run: Any) -> RunMeasures:
    """The measures of a `flightuq.study.data.RunData` (its folder's buffer read for the coverage)."""
    from flightuq.run_files import parse_run_scenario

    scenario = parse_run_scenario(run.scenario, run.key)
    goal = scenario.goal.at_deg
    start_lon = sum(scenario.start.lon_deg) / 2
    detector = scenario.detectors[0]
    third = run.total_steps // 3
    cov_third = cov_final = None
    obs = read_observations(run.folder) if run.folder is not None else None
    n = 0 if obs is None else len(obs)
    if obs is not None and n:
        lat, lon = positions_from_observations(
            obs, detector.lat_deg, detector.lon_deg, scenario.observation.distance_scale_m
        )
        cov_final = coverage_fraction(coverage_counts(lat, lon, goal))
        if n >= third:
            cov_third = coverage_fraction(coverage_counts(lat[:third], lon[:third], goal))
    steps, success = success_curve(run.evals)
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
        first_success=steps_to_first_success(run.evals),
        to_target=steps_to_target(run.evals),
        sustained=steps_to_sustained(run.evals),
        final_success=final_success(run.evals),
        runaway=run.runaway is not None,
        runaway_step=None if run.runaway is None else int(run.runaway["step"]),
        eval_steps=steps,
        eval_success=success,
        coverage_third=cov_third,
        coverage_final=cov_final,
        buffer_steps=n,
    )


@dataclass(frozen=True)
class StudyVerdicts:
    cells: tuple[CellVerdict, ...]
    by_distance: dict[float, str]
    overall: str
    unpaired: tuple[
        str, ...
    ]  # runs with the bonus that have no lambda_e = 0 partner (same distance, rule, seed)


def study_verdicts(measures: Sequence[RunMeasures]) -> StudyVerdicts:
    """Every (distance, lambda_e > 0, rule) cell against lambda_e = 0, then per distance and overall."""
    base = {(m.distance_deg, m.rule, m.seed): m for m in measures if m.lambda_e == 0.0}
    grouped: dict[tuple[float, float, str], dict[int, tuple[int | None, int | None]]] = {}
    unpaired = []
    for m in measures:
        if m.lambda_e == 0.0:
            continue
        partner = base.get((m.distance_deg, m.rule, m.seed))
        if partner is None:
            unpaired.append(m.key)
            continue
        grouped.setdefault((m.distance_deg, m.lambda_e, m.rule), {})[m.seed] = (
            m.to_target,
            partner.to_target,
        )
    cells = tuple(cell_verdict(d, lam, rule, pairs) for (d, lam, rule), pairs in sorted(grouped.items()))
    by_distance = {
        d: distance_verdict(c for c in cells if c.distance_deg == d)
        for d in sorted({c.distance_deg for c in cells})
    }
    return StudyVerdicts(cells, by_distance, overall_verdict(by_distance), tuple(unpaired))


def median_steps(values: Iterable[int | None]) -> float:
    """Median of step counts with "not reached" as +inf (so a median of mostly-censored seeds is inf)."""
    xs = [math.inf if v is None else float(v) for v in values]
    return float(np.median(xs)) if xs else math.nan
