"""Fast-vs-fidelity comparison: the same episodes on the kinematic and the JSBSim backend.

Per episode (reset seed = seed + k, so both backends start from the same state):
- closed loop: the controller flies each backend on that backend's own observations;
- open loop: the actions the controller chose on the kinematic backend are replayed on JSBSim, so any
  difference in the tracks is the models' difference, not the controller's reaction to it.
Divergence at decision k is the WGS84 geodesic distance between the two positions at k (and the heading
difference); "distance flown" after k decisions is airspeed × decision interval × k.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.controllers.base import Controller
from flightuq.episodes.episode import Episode
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import summarize
from flightuq.geodesy import inverse, wrap_deg
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID
from flightuq.scenario import Scenario, load_scenario

BACKENDS = ("kinematic", "jsbsim")
REPORT_DECISIONS = (1, 5, 10, 25, 50, 100, 200, 400)
# The kinematic model counts as calibrated when the median open-loop divergence after this many decisions is
# at most CALIBRATION_PERCENT of the distance flown (docs/performance.md).
CALIBRATION_DECISION = 50
CALIBRATION_PERCENT = 5.0


@dataclass
class EpisodeComparison:
    """One episode's three flights: kinematic (closed loop), JSBSim closed loop, JSBSim replaying the
    kinematic flight's actions (open loop)."""

    index: int
    seed: int
    kinematic: Episode
    jsbsim: Episode
    jsbsim_open_loop: Episode

    def open_loop_divergence(self) -> tuple[np.ndarray, np.ndarray]:
        """(position m, heading deg) per decision, over the replayed actions only."""
        return divergence(self.kinematic, self.jsbsim_open_loop, limit=self.kinematic.decisions + 1)

    def closed_loop_divergence(self) -> tuple[np.ndarray, np.ndarray]:
        return divergence(self.kinematic, self.jsbsim)


def divergence(a: Episode, b: Episode, limit: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Geodesic distance (m) and absolute heading difference (deg) at each decision both flights reached."""
    n = min(len(a), len(b), limit or 1 << 30)
    dist, _ = inverse(a.lat_deg[:n].copy(), a.lon_deg[:n].copy(), b.lat_deg[:n].copy(), b.lon_deg[:n].copy())
    return np.asarray(dist), np.abs(wrap_deg(a.heading_deg[:n] - b.heading_deg[:n]))


def run_comparison(
    scenario: str | Scenario,
    controller: Controller,
    *,
    episodes: int,
    seed: int,
    on_episode: Callable[[EpisodeComparison], None] | None = None,
) -> list[EpisodeComparison]:
    """Fly `episodes` comparisons with `controller` (reset before each flight)."""
    scenario = load_scenario(scenario)
    envs = {
        "kinematic": gym.make(KINEMATIC_ID, scenario=scenario),
        "jsbsim": gym.make(JSBSIM_ID, scenario=scenario),
    }
    out = []
    try:
        for k in range(episodes):
            s = seed + k
            kin = fly_episode(envs["kinematic"], controller, index=k, seed=s)
            jsb = fly_episode(envs["jsbsim"], controller, index=k, seed=s)
            replay = fly_episode(envs["jsbsim"], controller, index=k, seed=s, actions=kin.actions)
            comparison = EpisodeComparison(k, s, kin, jsb, replay)
            out.append(comparison)
            if on_episode is not None:
                on_episode(comparison)
    finally:
        for env in envs.values():
            env.close()
    return out


def _per_decision(series: list[np.ndarray]) -> dict[str, list[float]]:
    """Median and 90th percentile over episodes at each decision index (episodes that reached it)."""
    length = max((len(s) for s in series), default=0)
    med, p90, count = [], [], []
    for i in range(length):
        values = np.array([s[i] for s in series if len(s) > i])
        med.append(float(np.median(values)))
        p90.append(float(np.percentile(values, 90)))
        count.append(len(values))
    return {"median": med, "p90": p90, "episodes": count}


def _at(series: dict[str, list[float]], decision: int) -> float | None:
    return series["median"][decision] if decision < len(series["median"]) else None


def build_report(
    scenario: Scenario, controller: str, comparisons: list[EpisodeComparison], *, seed: int, wall_s: float
) -> dict[str, Any]:
    """Everything the Markdown and JSON reports show (plain data)."""
    leg_m = scenario.aircraft.airspeed_mps * scenario.timing.decision_interval_s
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "aircraft": scenario.aircraft.model,
        "controller": controller,
        "episodes": len(comparisons),
        "seed": seed,
        "distance_per_decision_m": leg_m,
        "wall_s": wall_s,
    }
    for loop in ("open_loop", "closed_loop"):
        pairs = [getattr(c, f"{loop}_divergence")() for c in comparisons]
        position = _per_decision([p for p, _ in pairs])
        heading = _per_decision([h for _, h in pairs])
        other = [c.jsbsim_open_loop if loop == "open_loop" else c.jsbsim for c in comparisons]
        agree = [c.kinematic.outcome == o.outcome for c, o in zip(comparisons, other, strict=True)]
        at = {}
        for d in REPORT_DECISIONS:
            m = _at(position, d)
            if m is not None:
                at[str(d)] = {
                    "position_m": m,
                    "percent_of_distance": 100.0 * m / (leg_m * d),
                    "heading_deg": _at(heading, d),
                    "episodes": position["episodes"][d],
                }
        report[loop] = {
            "position_divergence_m": position,
            "heading_divergence_deg": heading,
            "at_decision": at,
            "outcome_agreement": float(np.mean(agree)) if agree else 0.0,
            "outcomes": {
                "kinematic": [c.kinematic.outcome for c in comparisons],
                "jsbsim": [o.outcome for o in other],
            },
        }
    cal = report["open_loop"]["at_decision"].get(str(CALIBRATION_DECISION))
    report["calibration"] = {
        "decision": CALIBRATION_DECISION,
        "median_position_divergence_m": None if cal is None else cal["position_m"],
        "percent_of_distance": None if cal is None else cal["percent_of_distance"],
        "limit_percent": CALIBRATION_PERCENT,
        "within_limit": None if cal is None else cal["percent_of_distance"] <= CALIBRATION_PERCENT,
    }
    report["backends"] = {}
    for name in BACKENDS:
        flights = [getattr(c, name) for c in comparisons]
        decisions = sum(f.decisions for f in flights)
        report["backends"][name] = {
            **summarize(flights),
            "wall_s_per_decision": sum(f.wall_s for f in flights) / max(decisions, 1),
            "failures": [f.failure for f in flights if f.failure is not None],
        }
    k, j = (report["backends"][n]["wall_s_per_decision"] for n in BACKENDS)
    report["speed_ratio_kinematic_to_jsbsim"] = j / k if k > 0 else None
    return report


def markdown_report(report: dict[str, Any]) -> str:
    """The report as Markdown (the same figures as the JSON)."""
    lines = [
        f"# Fast vs fidelity: {report['scenario']} ({report['aircraft']}), controller {report['controller']}",
        "",
        f"{report['episodes']} episodes, reset seeds {report['seed']}..{report['seed'] + report['episodes'] - 1}; "
        f"{report['distance_per_decision_m']:.0f} m flown per decision.",
        "",
        "## Per backend (closed loop)",
        "",
        "| backend | success | detected | truncated | failure | mean return | mean decisions | wall ms/decision |",
        "|:--|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for name, b in report["backends"].items():
        lines.append(
            f"| {name} | {b['success_rate']:.0%} | {b['detection_rate']:.0%} | {b['truncation_rate']:.0%} | "
            f"{b['failure_rate']:.0%} | {b['mean_return']:.1f} | {b['mean_decisions']:.0f} | "
            f"{1000 * b['wall_s_per_decision']:.3f} |"
        )
    ratio = report["speed_ratio_kinematic_to_jsbsim"]
    if ratio is not None:
        lines += [
            "",
            f"The kinematic backend is {ratio:.0f}x faster per decision (controller time included).",
        ]
    for loop, title in (
        ("open_loop", "Open loop (kinematic actions replayed on JSBSim)"),
        ("closed_loop", "Closed loop (the controller on each backend)"),
    ):
        r = report[loop]
        lines += [
            "",
            f"## {title}",
            "",
            f"Outcome agreement: {r['outcome_agreement']:.0%}.",
            "",
            "| decision | median position divergence | % of distance flown | median heading divergence "
            "| episodes |",
            "|--:|--:|--:|--:|--:|",
        ]
        for d, v in r["at_decision"].items():
            lines.append(
                f"| {d} | {v['position_m']:.0f} m | {v['percent_of_distance']:.2f} % | "
                f"{v['heading_deg']:.2f}° | {v['episodes']} |"
            )
    cal = report["calibration"]
    lines += ["", "## Calibration", ""]
    if cal["percent_of_distance"] is None:
        lines.append(f"No episode reached decision {cal['decision']}: not measured.")
    else:
        verdict = "within" if cal["within_limit"] else "OUTSIDE"
        lines.append(
            f"Open loop, median position divergence after {cal['decision']} decisions: "
            f"{cal['median_position_divergence_m']:.0f} m = {cal['percent_of_distance']:.2f} % of the "
            f"distance flown ({verdict} the {cal['limit_percent']:.0f} % limit)."
        )
    return "\n".join(lines) + "\n"


def timed_comparison(
    scenario: Scenario,
    controller: Controller,
    *,
    label: str,
    episodes: int,
    seed: int,
    on_episode: Callable[[EpisodeComparison], None] | None = None,
) -> tuple[list[EpisodeComparison], dict[str, Any]]:
    """`run_comparison` plus its report."""
    t0 = time.perf_counter()
    comparisons = run_comparison(scenario, controller, episodes=episodes, seed=seed, on_episode=on_episode)
    report = build_report(scenario, label, comparisons, seed=seed, wall_s=time.perf_counter() - t0)
    return comparisons, report
