"""Fast vs fidelity: the same episodes on the kinematic and the JSBSim backend.

Per episode (reset seed = seed + k, so every flight starts from the same state and takes the same
detection draws):
- closed loop: the controller flies each backend on that backend's own observations;
- open loop: the actions the controller chose on the kinematic backend are replayed on JSBSim, so any
  difference in the tracks is the models' difference, not the controller's reaction to it.

On a scenario with weather both backends fly it, and two more cases measure the gap a user ignores who
trains without it: the kinematic model in still air (`without_weather`) against JSBSim in the weather.
Open loop, JSBSim in the weather replays the actions the controller chose on the still-air model: the same
actions on both, so the divergence is what the still-air model mispredicts (the wind's drift, the
turbulence), not the controller's reaction. Closed loop, the still-air flight is set against the
controller flying JSBSim in the weather (the same JSBSim flight as the weather case's closed loop).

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
from flightuq.dynamics.weather import Weather, wind_from, without_weather
from flightuq.episodes.episode import Episode
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import summarize
from flightuq.episodes.wind import describe_weather
from flightuq.geodesy import inverse, wrap_deg
from flightuq.registration import BACKENDS, JSBSIM_ID, KINEMATIC_ID
from flightuq.scenario import Scenario, load_scenario

STILL_AIR = "kinematic_still_air"  # the kinematic model flown without the scenario's weather
REPORT_DECISIONS = (1, 5, 10, 25, 50, 100, 200, 400)
# The kinematic model counts as calibrated when the median open-loop divergence after this many decisions is
# at most CALIBRATION_PERCENT of the distance flown (docs/performance.md).
CALIBRATION_DECISION = 50
CALIBRATION_PERCENT = 5.0


@dataclass(frozen=True)
class Case:
    """A kinematic flight (`reference`, an `EpisodeComparison` field) set against a JSBSim one (`other`);
    `open_loop`: `other` replays `reference`'s actions, so they are compared over those decisions only."""

    name: str
    title: str
    reference: str
    other: str
    open_loop: bool


CASES = (
    Case(
        "open_loop", "Open loop (kinematic actions replayed on JSBSim)", "kinematic", "jsbsim_open_loop", True
    ),
    Case("closed_loop", "Closed loop (the controller on each backend)", "kinematic", "jsbsim", False),
    Case(
        "still_air_open_loop",
        "Still-air kinematic vs JSBSim in the weather, open loop (its actions replayed)",
        STILL_AIR,
        "jsbsim_still_air_open_loop",
        True,
    ),
    Case(
        "still_air_closed_loop",
        "Still-air kinematic vs JSBSim in the weather, closed loop",
        STILL_AIR,
        "jsbsim",
        False,
    ),
)


@dataclass
class EpisodeComparison:
    """One episode's flights: kinematic (closed loop), JSBSim closed loop, JSBSim replaying the kinematic
    flight's actions (open loop); on a scenario with weather also the kinematic model in still air and
    JSBSim (in the weather) replaying its actions."""

    index: int
    seed: int
    kinematic: Episode
    jsbsim: Episode
    jsbsim_open_loop: Episode
    kinematic_still_air: Episode | None = None
    jsbsim_still_air_open_loop: Episode | None = None

    def has(self, case: Case) -> bool:
        return getattr(self, case.reference) is not None and getattr(self, case.other) is not None

    def case_divergence(self, case: Case) -> tuple[np.ndarray, np.ndarray]:
        """(position m, heading deg) per decision of `case` (open loop: over the replayed actions only)."""
        reference, other = getattr(self, case.reference), getattr(self, case.other)
        return divergence(reference, other, limit=reference.decisions + 1 if case.open_loop else None)

    def open_loop_divergence(self) -> tuple[np.ndarray, np.ndarray]:
        return self.case_divergence(CASES[0])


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
    """Fly `episodes` comparisons with `controller` (reset before each flight); on a scenario with weather
    the still-air cases too."""
    scenario = load_scenario(scenario)
    envs = {
        "kinematic": gym.make(KINEMATIC_ID, scenario=scenario),
        "jsbsim": gym.make(JSBSIM_ID, scenario=scenario),
    }
    if has_weather(scenario):
        envs[STILL_AIR] = gym.make(KINEMATIC_ID, scenario=without_weather(scenario))
    out = []
    try:
        for k in range(episodes):
            s = seed + k
            kin = fly_episode(envs["kinematic"], controller, index=k, seed=s)
            jsb = fly_episode(envs["jsbsim"], controller, index=k, seed=s)
            replay = fly_episode(envs["jsbsim"], controller, index=k, seed=s, actions=kin.actions)
            comparison = EpisodeComparison(k, s, kin, jsb, replay)
            if STILL_AIR in envs:
                still = fly_episode(envs[STILL_AIR], controller, index=k, seed=s)
                comparison.kinematic_still_air = still
                comparison.jsbsim_still_air_open_loop = fly_episode(
                    envs["jsbsim"], controller, index=k, seed=s, actions=still.actions
                )
            out.append(comparison)
            if on_episode is not None:
                on_episode(comparison)
    finally:
        for env in envs.values():
            env.close()
    return out


def has_weather(scenario: Scenario) -> bool:
    return not Weather(scenario).still_air


def _per_decision(series: list[np.ndarray]) -> dict[str, list[float]]:
    """Median, quartiles and 90th percentile over episodes at each decision index (episodes that reached
    it)."""
    length = max((len(s) for s in series), default=0)
    out: dict[str, list[float]] = {"median": [], "p25": [], "p75": [], "p90": [], "episodes": []}
    for i in range(length):
        values = np.array([s[i] for s in series if len(s) > i])
        p25, med, p75, p90 = np.percentile(values, [25, 50, 75, 90])
        for key, v in (("median", med), ("p25", p25), ("p75", p75), ("p90", p90)):
            out[key].append(float(v))
        out["episodes"].append(len(values))
    return out


def _at(series: dict[str, list[float]], decision: int, key: str = "median") -> float | None:
    return series[key][decision] if decision < len(series[key]) else None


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
    cases = [case for case in CASES if comparisons and all(c.has(case) for c in comparisons)]
    report["weather"] = describe_weather(scenario)
    report["cases"] = {case.name: case.title for case in cases}
    report["episode_winds"] = [_wind_of(c.kinematic) for c in comparisons]
    for case in cases:
        report[case.name] = _case_report(case, comparisons, leg_m)
    cal = report["open_loop"]["at_decision"].get(str(CALIBRATION_DECISION))
    report["calibration"] = {
        "decision": CALIBRATION_DECISION,
        "median_position_divergence_m": None if cal is None else cal["position_m"],
        "percent_of_distance": None if cal is None else cal["percent_of_distance"],
        "limit_percent": CALIBRATION_PERCENT,
        "within_limit": None if cal is None else cal["percent_of_distance"] <= CALIBRATION_PERCENT,
        # The limit is the turn model's, set in still air; in turbulence the backends draw different gusts.
        "turbulence": scenario.turbulence.severity > 0 or bool(scenario.turbulence_zones),
    }
    report["backends"] = {}
    for name in (*BACKENDS, STILL_AIR):
        flights = [getattr(c, name) for c in comparisons]
        if not flights or any(f is None for f in flights):
            continue
        decisions = sum(f.decisions for f in flights)
        report["backends"][name] = {
            **summarize(flights),
            "wall_s_per_decision": sum(f.wall_s for f in flights) / max(decisions, 1),
            "failures": [f.failure for f in flights if f.failure is not None],
        }
    k, j = (report["backends"][n]["wall_s_per_decision"] for n in BACKENDS)
    report["speed_ratio_kinematic_to_jsbsim"] = j / k if k > 0 else None
    return report


def _case_report(case: Case, comparisons: list[EpisodeComparison], leg_m: float) -> dict[str, Any]:
    """One case's divergence per decision (median, quartiles, p90 over episodes), at `REPORT_DECISIONS`,
    and how often its two flights ended alike."""
    pairs = [c.case_divergence(case) for c in comparisons]
    position = _per_decision([p for p, _ in pairs])
    heading = _per_decision([h for _, h in pairs])
    flights = [(getattr(c, case.reference), getattr(c, case.other)) for c in comparisons]
    at = {}
    for d in REPORT_DECISIONS:
        m = _at(position, d)
        if m is not None:
            at[str(d)] = {
                "position_m": m,
                "p90_position_m": _at(position, d, "p90"),
                "percent_of_distance": 100.0 * m / (leg_m * d),
                "heading_deg": _at(heading, d),
                "episodes": position["episodes"][d],
            }
    return {
        "title": case.title,
        "position_divergence_m": position,
        "heading_divergence_deg": heading,
        "at_decision": at,
        "outcome_agreement": float(np.mean([a.outcome == b.outcome for a, b in flights])) if flights else 0.0,
        "outcomes": {"kinematic": [a.outcome for a, _ in flights], "jsbsim": [b.outcome for _, b in flights]},
    }


def _wind_of(episode: Episode) -> dict[str, float]:
    """The episode's wind as flown (what a randomised wind drew), towards and meteorological."""
    north, east = episode.wind_mps
    speed, from_deg = wind_from(np.float64(north), np.float64(east))
    return {"north_mps": north, "east_mps": east, "speed_mps": float(speed), "from_deg": float(from_deg)}


def markdown_report(report: dict[str, Any]) -> str:
    """The report as Markdown (the same figures as the JSON)."""
    lines = [
        f"# Fast vs fidelity: {report['scenario']} ({report['aircraft']}), controller {report['controller']}",
        "",
        f"{report['episodes']} episodes, reset seeds {report['seed']}..{report['seed'] + report['episodes'] - 1}; "
        f"{report['distance_per_decision_m']:.0f} m flown per decision. Weather: {report['weather']}.",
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
    shown = [
        d for d in map(str, REPORT_DECISIONS) if any(d in report[n]["at_decision"] for n in report["cases"])
    ]
    lines += [
        "",
        "## Position divergence per case: median (p90) after k decisions",
        "",
        "| case | " + " | ".join(shown) + " |",
        "|:--|" + "--:|" * len(shown),
    ]
    for name in report["cases"]:
        at = report[name]["at_decision"]
        cells = [
            f"{at[d]['position_m']:.0f} m ({at[d]['p90_position_m']:.0f})" if d in at else "" for d in shown
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for name, title in report["cases"].items():
        r = report[name]
        lines += [
            "",
            f"## {title}",
            "",
            f"Outcome agreement: {r['outcome_agreement']:.0%}.",
            "",
            "| decision | median position divergence | p90 | % of distance flown | median heading divergence "
            "| episodes |",
            "|--:|--:|--:|--:|--:|--:|",
        ]
        for d, v in r["at_decision"].items():
            lines.append(
                f"| {d} | {v['position_m']:.0f} m | {v['p90_position_m']:.0f} m | "
                f"{v['percent_of_distance']:.2f} % | {v['heading_deg']:.2f}° | {v['episodes']} |"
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
        lines += ["", _calibration_note(cal)]
    return "\n".join(lines) + "\n"


def _calibration_note(cal: dict[str, Any]) -> str:
    """What the limit is, and whether it applies to this scenario."""
    note = (
        f"The limit is the kinematic model's calibration target: its turn, fitted to JSBSim's, keeps the "
        f"replayed tracks within {cal['limit_percent']:.0f} % of the distance flown after {cal['decision']} "
        "decisions in still air (`flightuq compare --scenario paper` checks it)."
    )
    if cal.get("turbulence"):
        note += (
            " This scenario has turbulence: the kinematic model's gusts match JSBSim's statistically, not "
            "gust by gust (docs/weather.md), so the open-loop tracks drift apart like a random walk and a "
            "divergence beyond the limit here says nothing against the calibration."
        )
    elif cal["within_limit"] is False:
        note += " Outside it, the fast model's tracks are not a stand-in for JSBSim's on this scenario."
    return note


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
