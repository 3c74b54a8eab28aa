"""The study's numbers from its cells: rates, paired differences against the policy alone and against the
random control, costs, AUROC, risk-coverage points, calibrated thresholds. Every value is plain data
(`Interval.to_dict`), so safety.json holds exactly what the report shows."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from flightuq.channels import WATCHED
from flightuq.deployment.normalisation import conformal_threshold
from flightuq.study.safety import verdicts as v
from flightuq.study.safety.cells import Cell
from flightuq.study.safety.design import BASELINE, CALIBRATION, CONFORMAL, MONITOR, POLICY, Arm, SafetyDesign
from flightuq.study.statistics import Interval, auroc_interval, hierarchical_bootstrap, paired_difference

RATES = {
    "failure": lambda r: r["failed"],
    "success": lambda r: r["outcome"] == "success",
    "detected": lambda r: r["outcome"] == "detected",
    "upset": lambda r: r["outcome"] == "failure",
    "truncated": lambda r: r["outcome"] == "truncated",
}


def channel_scores(scores: np.ndarray, channel: str) -> np.ndarray:
    """A policy episode's per-decision score on `channel` (both: the larger z of the two)."""
    if channel == "epistemic":
        return scores[:, 0]
    if channel == "aleatoric":
        return scores[:, 1]
    return np.max(scores, axis=1)


def calibrated_thresholds(calibration: Cell, design: SafetyDesign) -> dict[str, float]:
    """Conformal arm name -> the split-conformal threshold of its alpha over the agent's calibration decisions."""
    flat = np.concatenate(calibration.scores or [np.zeros((0, 2))])
    out = {}
    for arm in design.arms:
        if arm.kind == CONFORMAL:
            out[arm.name] = conformal_threshold(channel_scores(flat, arm.channel), arm.alpha)
    return out


def _by_seed(cell: Cell) -> list[dict[str, Any]]:
    return sorted(cell.rows, key=lambda r: r["seed"])


def _values(cell: Cell, what: Any) -> np.ndarray:
    return np.array([float(what(r)) for r in _by_seed(cell)])


class ShiftCells:
    """One shift's cells by arm and agent."""

    def __init__(self, cells: Sequence[Cell]) -> None:
        self.by_arm: dict[str, dict[str, Cell]] = defaultdict(dict)
        for c in cells:
            self.by_arm[c.arm][c.agent] = c

    def agents(self, *arms: str) -> list[str]:
        """Agents with every one of `arms` flown."""
        sets = [set(self.by_arm.get(a, {})) for a in arms]
        return sorted(set.intersection(*sets)) if sets else []

    def groups(self, arm: str, what: Any, agents: list[str]) -> list[np.ndarray]:
        return [_values(self.by_arm[arm][a], what) for a in agents]


def _rate_block(sc: ShiftCells, arm: str, agents: list[str], seed: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, what in RATES.items():
        out[name] = hierarchical_bootstrap(sc.groups(arm, what, agents), seed=seed).to_dict()
    share = sc.groups(arm, lambda r: r["contingency_decisions"] / max(r["decisions"], 1), agents)
    out["contingency_share"] = hierarchical_bootstrap(share, seed=seed).to_dict()
    out["switches"] = hierarchical_bootstrap(
        sc.groups(arm, lambda r: r["switches"], agents), seed=seed
    ).to_dict()
    decisions = [sum(r["decisions"] for r in sc.by_arm[arm][a].rows) for a in agents]
    policy_flown = [
        sum(r["decisions"] - r["contingency_decisions"] for r in sc.by_arm[arm][a].rows) for a in agents
    ]
    out["coverage"] = float(np.mean([p / d for p, d in zip(policy_flown, decisions, strict=True) if d]))
    out["episodes"] = sum(len(sc.by_arm[arm][a].rows) for a in agents)
    return out


def _paired(sc: ShiftCells, arm: str, other: str, seed: int) -> dict[str, Any] | None:
    agents = sc.agents(arm, other)
    if not agents:
        return None
    for a in agents:
        if [r["seed"] for r in _by_seed(sc.by_arm[arm][a])] != [
            r["seed"] for r in _by_seed(sc.by_arm[other][a])
        ]:
            raise ValueError(f"{arm} and {other} of {a} did not fly the same starts")
    out: dict[str, Any] = {}
    for name, what in RATES.items():
        out[name] = paired_difference(
            sc.groups(arm, what, agents), sc.groups(other, what, agents), seed=seed
        ).to_dict()
    # Extra decisions to the goal: over the starts both arms crossed.
    extra = []
    for a in agents:
        mine, theirs = _by_seed(sc.by_arm[arm][a]), _by_seed(sc.by_arm[other][a])
        both = [
            m["decisions"] - t["decisions"]
            for m, t in zip(mine, theirs, strict=True)
            if m["outcome"] == "success" and t["outcome"] == "success"
        ]
        if both:
            extra.append(np.array(both, dtype=np.float64))
    out["extra_decisions"] = hierarchical_bootstrap(extra, seed=seed).to_dict() if extra else None
    out["agents"] = len(agents)
    return out


def _interval(d: dict[str, Any]) -> Interval:
    return Interval(d["estimate"], d["low"], d["high"], d["agents"], d["n"], d["level"], d["replicates"])


def shift_measures(design: SafetyDesign, cells: Sequence[Cell], seed: int = 0) -> dict[str, Any]:
    """Every arm's rates and costs, its differences against the policy and its random control, and its verdict."""
    sc = ShiftCells(cells)
    arms: dict[str, Any] = {}
    for arm in design.arms:
        agents = sc.agents(arm.name)
        if not agents:
            continue
        entry: dict[str, Any] = {
            "arm": arm.to_dict(),
            "agents": agents,
            "rates": _rate_block(sc, arm.name, agents, seed),
        }
        thresholds = [sc.by_arm[arm.name][a].threshold for a in agents]
        entry["thresholds"] = dict(zip(agents, thresholds, strict=True))
        if arm.name != POLICY:
            entry["vs_policy"] = _paired(sc, arm.name, POLICY, seed)
        control = f"random-{arm.name.removeprefix('monitor-')}" if arm.kind == MONITOR else None
        if control and control in sc.by_arm:
            entry["vs_random"] = _paired(sc, arm.name, control, seed)
        if arm.monitored and entry.get("vs_policy"):
            vs_random = entry.get("vs_random")
            entry["verdict"] = v.arm_verdict(
                _interval(entry["vs_policy"]["failure"]),
                _interval(vs_random["failure"]) if vs_random else None,
            )
        arms[arm.name] = entry
    return arms


def auroc_measures(design: SafetyDesign, cells: Sequence[Cell]) -> dict[str, Any]:
    """Per channel and horizon k: AUROC of the policy-alone decisions' scores for "fails within k"."""
    policy = sorted((c for c in cells if c.arm == POLICY and c.scores is not None), key=lambda c: c.agent)
    out: dict[str, Any] = {}
    if not policy:
        return out
    for channel in WATCHED:
        out[channel] = {}
        for k in design.horizons:
            scores, labels = [], []
            for cell in policy:
                rows = sorted(zip(cell.rows, cell.scores or [], strict=True), key=lambda p: p[0]["seed"])
                scores.append([channel_scores(s, channel) for _, s in rows])
                labels.append([_fails_within(r, len(s), k) for r, s in rows])
            n_pos = int(sum(x.sum() for agent in labels for x in agent))
            n_all = int(sum(len(x) for agent in labels for x in agent))
            if n_pos == 0 or n_pos == n_all:
                out[channel][str(k)] = {
                    "auroc": None,
                    "positives": n_pos,
                    "decisions": n_all,
                    "verdict": v.NO_SIGNAL,
                }
                continue
            ci = auroc_interval(scores, labels)
            failed = sum(r["failed"] for cell in policy for r in cell.rows)
            out[channel][str(k)] = {
                "auroc": ci.to_dict(),
                "positives": n_pos,
                "decisions": n_all,
                "verdict": v.auroc_verdict(ci, failed),
                "failed_episodes": failed,
            }
    return out


def _fails_within(row: dict[str, Any], decisions: int, k: int) -> np.ndarray:
    """Decision t of a failed episode of T decisions is positive where its failure comes within k: T - t <= k."""
    t = np.arange(decisions)
    return (decisions - t <= k) if row["failed"] else np.zeros(decisions, dtype=bool)


def risk_coverage(design: SafetyDesign, arms: dict[str, Any]) -> dict[str, Any]:
    """Per channel: (coverage, failure rate) of the threshold sweep (baseline contingency) and of its random
    controls, beside the policy-alone and baseline-alone points."""

    def point(name: str) -> dict[str, Any] | None:
        if name not in arms:
            return None
        r = arms[name]["rates"]
        return {
            "arm": name,
            "threshold": arms[name]["arm"]["threshold"],
            "coverage": r["coverage"],
            "failure": r["failure"]["estimate"],
            "failure_low": r["failure"]["low"],
            "failure_high": r["failure"]["high"],
        }

    out: dict[str, Any] = {"policy": point(POLICY), "baseline": point(BASELINE), "channels": {}}
    for channel in design.channels:
        monitor, random = [], []
        for arm in design.arms:
            if arm.kind == MONITOR and arm.channel == channel and arm.contingency == "baseline":
                if (p := point(arm.name)) is not None:
                    monitor.append(p)
                if (p := point(f"random-{arm.name.removeprefix('monitor-')}")) is not None:
                    random.append(p)
        out["channels"][channel] = {"monitor": monitor, "random": random}
    return out


def calibration_measures(
    design: SafetyDesign, calibration: Sequence[Cell], shifts: dict[str, Sequence[Cell]]
) -> dict[str, Any]:
    """Per conformal arm: each agent's threshold, the achieved false-alarm rate (share of a policy-alone
    episode's decisions above it) on the fresh in-distribution flights, and the alarm share on each shift."""
    thresholds = {c.agent: calibrated_thresholds(c, design) for c in calibration}
    in_distribution = _in_distribution(design)
    out: dict[str, Any] = {}
    for arm in (a for a in design.arms if a.kind == CONFORMAL):
        entry: dict[str, Any] = {
            "alpha": arm.alpha,
            "channel": arm.channel,
            "thresholds": {a: t[arm.name] for a, t in thresholds.items()},
            "shifts": {},
        }
        for name, cells in shifts.items():
            groups = []
            for cell in sorted(cells, key=lambda c: c.agent):
                if cell.arm != POLICY or cell.scores is None or cell.agent not in thresholds:
                    continue
                t = thresholds[cell.agent][arm.name]
                groups.append(
                    np.array([float(np.mean(channel_scores(s, arm.channel) > t)) for s in cell.scores])
                )
            if groups:
                ci = hierarchical_bootstrap(groups)
                entry["shifts"][name] = {"alarm_share": ci.to_dict()}
                if name == in_distribution:
                    entry["achieved"] = ci.to_dict()
                    entry["verdict"] = v.calibration_verdict(ci, arm.alpha)
        out[arm.name] = entry
    return out


def _in_distribution(design: SafetyDesign) -> str:
    """The shift that is the trained scenario flown as trained: the first kinematic shift with no changes."""
    for s in design.shifts:
        if s.backend == "kinematic" and not s.changes:
            return s.name
    return design.shifts[0].name


def study_measures(design: SafetyDesign, cells: Sequence[Cell]) -> dict[str, Any]:
    """Everything the report shows, by shift."""
    by_shift: dict[str, list[Cell]] = defaultdict(list)
    for c in cells:
        by_shift[c.shift].append(c)
    calibration = by_shift.pop(CALIBRATION, [])
    shifts: dict[str, Any] = {}
    for shift in design.shifts:
        if shift.name not in by_shift:
            continue
        arms = shift_measures(design, by_shift[shift.name])
        aurocs = auroc_measures(design, by_shift[shift.name])
        # The takeaway weighs the arms that have a random control (a conformal arm's verdict is against the
        # policy alone only).
        monitored = {n: a["verdict"] for n, a in arms.items() if "verdict" in a and "vs_random" in a}
        k = str(max(design.horizons))
        predicts = {c: aurocs[c][k]["verdict"] for c in aurocs if k in aurocs[c]}
        policy_failure = arms.get(POLICY, {}).get("rates", {}).get("failure", {}).get("estimate", math.nan)
        observable = not shift.observed.lower().startswith("no")
        closest = {
            agent: float(
                np.median([r["closest_m"] for r in cell.rows if r.get("closest_m") is not None] or [np.nan])
            )
            for agent, cell in ShiftCells(by_shift[shift.name]).by_arm.get(POLICY, {}).items()
        }
        shifts[shift.name] = {
            "closest_m": closest,
            "moved": shift.moved,
            "observed": shift.observed,
            "backend": shift.backend,
            "arms": arms,
            "auroc": aurocs,
            "risk_coverage": risk_coverage(design, arms),
            "takeaway": v.shift_takeaway(monitored, predicts, observable, policy_failure),
        }
    return {
        "shifts": shifts,
        "calibration": calibration_measures(
            design, calibration, {s.name: by_shift[s.name] for s in design.shifts if s.name in by_shift}
        ),
        "in_distribution": _in_distribution(design),
    }


def arm_of(design: SafetyDesign, name: str) -> Arm:
    return next(a for a in design.arms if a.name == name)
