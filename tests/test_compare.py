"""Fast-vs-fidelity comparison: divergence formulas, open-loop replay, the report and the CLI command."""

from __future__ import annotations

import dataclasses
import json
import os
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from flightuq.cli import main
from flightuq.controllers import BaselineController
from flightuq.controllers.base import FunctionController
from flightuq.episodes.compare import (
    CASES,
    EpisodeComparison,
    build_report,
    divergence,
    markdown_report,
    run_comparison,
)
from flightuq.episodes.episode import Episode
from flightuq.registration import KINEMATIC_ID
from flightuq.scenario import Wind, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def tiny_scenario_file(tmp_path: Path, max_decisions: int = 52, wind: str = "") -> Path:
    """paper.toml with 5 s decisions and a step limit, so an episode is quick and ends truncated; `wind`:
    a `[wind]` table's body."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    data = tomllib.loads(text)
    assert data["timing"]["decision_interval_s"] == 20.0 and "wind" not in data
    text = text.replace("decision_interval_s = 20.0", "decision_interval_s = 5.0")
    text = text.replace("max_decisions = 800", f"max_decisions = {max_decisions}")
    text = text.replace('name = "paper"', 'name = "tiny"')
    if wind:
        text += f"\n[wind]\n{wind}\n"
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


def flies_wind(scenario) -> bool:
    """Whether the kinematic env reports the wind in `info` (the backends fly the weather)."""
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    try:
        return "wind_north_mps" in env.reset(seed=0)[1]
    finally:
        env.close()


def result_with(lat, lon, heading, outcome="truncated") -> Episode:
    n = len(lat)
    zeros = np.zeros(n)
    return Episode(
        step=np.arange(n),
        sim_time_s=20.0 * np.arange(n),
        lat_deg=lat,
        lon_deg=lon,
        heading_deg=heading,
        altitude_m=zeros,
        airspeed_mps=zeros,
        p_d=zeros,
        reward=zeros,
        controller=np.full(n, "baseline"),
        action=np.zeros(n),
        nearest_detector_m=np.full(n, 1e5),
        outcome=outcome,
        wall_s=0.1 * (n - 1),
    )


def test_divergence_is_the_geodesic_distance_and_wrapped_heading_difference():
    a = result_with([0.0, 0.0, 0.0], [3.0, 2.99, 2.98], [-90.0, -90.0, 179.0])
    b = result_with([0.0, 0.01, 0.0, 0.0], [3.0, 2.99, 2.98, 2.97], [-90.0, -90.0, -179.0, 0.0])
    dist, heading = divergence(a, b)
    assert len(dist) == 3  # the decisions both reached
    # 0.01 deg of latitude at the equator: WGS84 meridian radius of curvature a(1 - e^2) = 6335439 m.
    assert dist[1] == pytest.approx(6_335_439.327 * np.radians(0.01), rel=1e-6)
    assert dist[0] == 0.0 and dist[2] == 0.0
    np.testing.assert_allclose(heading, [0.0, 0.0, 2.0], atol=1e-12)
    assert len(divergence(a, b, limit=2)[0]) == 2


def test_report_percentages_follow_the_distance_flown():
    scenario = load_scenario("paper")
    n = 60
    lon = 3.0 - 0.009 * np.arange(n + 1)
    kin = result_with(np.zeros(n + 1), lon, np.full(n + 1, -90.0), outcome="success")
    shifted = result_with(np.full(n + 1, 0.001), lon, np.full(n + 1, -90.0), outcome="detected")
    c = EpisodeComparison(0, 0, kin, shifted, shifted)
    report = build_report(scenario, "baseline", [c], seed=0, wall_s=1.0)
    assert list(report["cases"]) == ["open_loop", "closed_loop"] and report["weather"] == "still air"
    leg = scenario.aircraft.airspeed_mps * scenario.timing.decision_interval_s
    at50 = report["open_loop"]["at_decision"]["50"]
    expected_m = 6_335_439.327 * np.radians(0.001)
    assert at50["position_m"] == pytest.approx(expected_m, rel=1e-5)
    assert at50["percent_of_distance"] == pytest.approx(100 * expected_m / (50 * leg), rel=1e-5)
    assert report["calibration"]["percent_of_distance"] == at50["percent_of_distance"]
    assert report["calibration"]["within_limit"] is True
    assert report["open_loop"]["outcome_agreement"] == 0.0
    assert report["backends"]["kinematic"]["success_rate"] == 1.0
    assert report["backends"]["jsbsim"]["detection_rate"] == 1.0
    assert report["backends"]["kinematic"]["wall_s_per_decision"] == pytest.approx(0.1)
    text = markdown_report(report)
    assert f"{at50['percent_of_distance']:.2f} % of the distance flown (within the 5 % limit)" in text


def test_every_case_reports_the_median_and_p90_over_episodes():
    scenario = dataclasses.replace(load_scenario("paper"), wind=Wind((15.0, 15.0), (270.0, 270.0)))
    n = 60
    lon = 3.0 - 0.009 * np.arange(n + 1)

    def at_lat(lat: float, outcome: str = "truncated") -> Episode:
        return result_with(np.full(n + 1, lat), lon, np.full(n + 1, -90.0), outcome=outcome)

    # Episode k: the weather model 0.001 k deg north of JSBSim, the still-air model 0.01 (k + 1) deg.
    comparisons = [
        EpisodeComparison(
            k, k, at_lat(0.001 * k), at_lat(0.0), at_lat(0.0), at_lat(0.01 * (k + 1)), at_lat(0.0)
        )
        for k in range(5)
    ]
    report = build_report(scenario, "baseline", comparisons, seed=0, wall_s=1.0)
    assert list(report["cases"]) == [c.name for c in CASES]
    assert report["weather"] == "wind 15 m/s from 270°"
    metres_per_deg = 6_335_439.327 * np.radians(1.0)  # meridian arc at the equator, per deg (small offsets)
    expected = {
        "open_loop": 0.001 * np.arange(5),
        "closed_loop": 0.001 * np.arange(5),
        "still_air_open_loop": 0.01 * np.arange(1, 6),
        "still_air_closed_loop": 0.01 * np.arange(1, 6),
    }
    text = markdown_report(report)
    for name, offsets in expected.items():
        metres = offsets * metres_per_deg
        at50 = report[name]["at_decision"]["50"]
        assert at50["position_m"] == pytest.approx(np.median(metres), rel=1e-4)
        assert at50["p90_position_m"] == pytest.approx(np.percentile(metres, 90), rel=1e-4)
        series = report[name]["position_divergence_m"]
        assert series["p25"][50] == pytest.approx(np.percentile(metres, 25), rel=1e-4)
        assert series["p75"][50] == pytest.approx(np.percentile(metres, 75), rel=1e-4)
        assert f"{at50['position_m']:.0f} m ({at50['p90_position_m']:.0f})" in text
        assert f"## {report['cases'][name]}" in text
    assert report["backends"]["kinematic_still_air"]["episodes"] == 5
    assert "| kinematic_still_air |" in text


def test_open_loop_replays_the_kinematic_actions_of_any_controller(tmp_path):
    scenario = parse_scenario(tomllib.loads(tiny_scenario_file(tmp_path, max_decisions=6).read_text()))
    calls = []

    def weave(obs):
        calls.append(obs)
        return np.array([0.8 if len(calls) % 2 else -0.8], dtype=np.float32)

    (c,) = run_comparison(scenario, FunctionController(weave, name="weave"), episodes=1, seed=4)
    assert c.kinematic.decisions == c.jsbsim.decisions == c.jsbsim_open_loop.decisions == 6
    np.testing.assert_array_equal(c.jsbsim_open_loop.actions, c.kinematic.actions)
    assert len(calls) == 12  # asked on the kinematic and on the closed-loop JSBSim flight, not on the replay
    assert set(c.jsbsim_open_loop.controller) == {"replay"} and set(c.jsbsim.controller) == {"weave"}
    # Same reset seed: same start on both backends.
    for key in ("lat_deg", "lon_deg", "heading_deg"):
        assert (
            getattr(c.kinematic, key)[0] == getattr(c.jsbsim, key)[0] == getattr(c.jsbsim_open_loop, key)[0]
        )
    position, _ = c.open_loop_divergence()
    assert position[0] == 0.0 and 0.0 < position[-1] < 0.05 * 6 * 250.0


def test_the_still_air_flight_starts_as_the_others_and_jsbsim_replays_its_actions(tmp_path):
    path = tiny_scenario_file(
        tmp_path, max_decisions=3, wind="speed_mps = [5.0, 20.0]\nfrom_deg = [0.0, 360.0]"
    )
    scenario = load_scenario(path)
    (c,) = run_comparison(scenario, BaselineController(scenario), episodes=1, seed=5)
    flights = [c.kinematic, c.jsbsim, c.jsbsim_open_loop, c.kinematic_still_air, c.jsbsim_still_air_open_loop]
    for key in ("lat_deg", "lon_deg", "heading_deg"):  # same reset seed: the same start on every flight
        assert len({float(getattr(f, key)[0]) for f in flights}) == 1, key
    np.testing.assert_array_equal(c.jsbsim_still_air_open_loop.actions, c.kinematic_still_air.actions)
    assert set(c.jsbsim_still_air_open_loop.controller) == {"replay"}
    assert c.kinematic_still_air.wind_mps == (0.0, 0.0)
    if flies_wind(scenario):  # the drawn wind, the same on both backends and on the replay
        assert (
            c.kinematic.wind_mps == c.jsbsim.wind_mps == c.jsbsim_still_air_open_loop.wind_mps != (0.0, 0.0)
        )


def test_compare_command_writes_markdown_and_json_with_every_field(tmp_path, capsys):
    scenario = tiny_scenario_file(tmp_path)
    out = tmp_path / "run"
    code = main(
        [
            "compare",
            "--scenario",
            str(scenario),
            "--controller",
            "baseline",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--out",
            str(out),
            "--no-record",
        ]
    )
    assert code == 0
    report = json.loads((out / "compare.json").read_text())
    assert (report["scenario"], report["episodes"], report["seed"], report["controller"]) == (
        "tiny",
        2,
        3,
        "baseline",
    )
    for loop in ("open_loop", "closed_loop"):
        r = report[loop]
        assert len(r["position_divergence_m"]["median"]) == 53  # start + 52 decisions
        assert len(r["heading_divergence_deg"]["median"]) == 53
        assert 0.0 <= r["outcome_agreement"] <= 1.0
        assert r["outcomes"]["kinematic"] == ["truncated", "truncated"]
    for name in ("kinematic", "jsbsim"):
        b = report["backends"][name]
        assert b["episodes"] == 2
        assert b["success_rate"] + b["detection_rate"] + b["truncation_rate"] + b["failure_rate"] == 1.0
        assert b["wall_s_per_decision"] > 0.0
    assert report["speed_ratio_kinematic_to_jsbsim"] > 1.0
    cal = report["calibration"]
    median_50 = report["open_loop"]["position_divergence_m"]["median"][50]
    assert cal["decision"] == 50 and cal["median_position_divergence_m"] == median_50
    assert cal["percent_of_distance"] == pytest.approx(100.0 * median_50 / (50 * 250.0))
    md = (out / "compare.md").read_text()
    assert md == capsys.readouterr().out.split("run folder:")[0].rstrip("\n") + "\n"
    assert "## Open loop" in md and "## Closed loop" in md and "| kinematic |" in md and "| jsbsim |" in md
    assert sorted(p.name for p in out.iterdir()) == ["compare.json", "compare.md", "divergence.png"]
    assert list(report["cases"]) == ["open_loop", "closed_loop"]  # still air: no still-air cases
    umask = os.umask(0)
    os.umask(umask)
    assert (out / "compare.json").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_compare_command_records_both_tracks_and_their_divergence(tmp_path):
    from support.readback import Recording

    out = tmp_path / "run"
    code = main(
        [
            "compare",
            "--scenario",
            str(tiny_scenario_file(tmp_path, max_decisions=4)),
            "--episodes",
            "1",
            "--out",
            str(out),
            "--record",
        ]
    )
    assert code == 0
    report = json.loads((out / "compare.json").read_text())
    rec = Recording(out / "compare.rrd")
    for loop, name in (("open_loop", "jsbsim_open_loop"), ("closed_loop", "jsbsim")):
        _, values = rec.scalars(f"/series/divergence_m/{name}_vs_kinematic/ep0000")
        np.testing.assert_allclose(
            values, report[loop]["position_divergence_m"]["median"], rtol=1e-9, atol=1e-9
        )
    for backend in ("kinematic", "jsbsim", "jsbsim_open_loop"):  # each flight's track on the map
        assert rec.entities(f"/map/tracks/{backend}/ep0000") == [f"/map/tracks/{backend}/ep0000"]


def test_compare_on_a_wind_scenario_flies_the_still_air_model_against_jsbsim_in_the_wind(tmp_path):
    from matplotlib.image import imread
    from support.readback import Recording

    path = tiny_scenario_file(tmp_path, max_decisions=6, wind="speed_mps = 15.0\nfrom_deg = 270.0")
    out = tmp_path / "run"
    assert main(["compare", "--scenario", str(path), "--episodes", "1", "--out", str(out), "--record"]) == 0
    report = json.loads((out / "compare.json").read_text())
    assert list(report["cases"]) == [c.name for c in CASES]
    assert report["weather"] == "wind 15 m/s from 270°"
    for name in report["cases"]:
        assert len(report[name]["position_divergence_m"]["median"]) == 7  # start + 6 decisions
    png = imread(out / "divergence.png")
    assert png.ndim == 3 and png.shape[0] > 300
    rec = Recording(out / "compare.rrd")
    _, values = rec.scalars("/series/divergence_m/jsbsim_still_air_open_loop_vs_kinematic_still_air/ep0000")
    np.testing.assert_allclose(values, report["still_air_open_loop"]["position_divergence_m"]["median"])
    for flight in ("kinematic_still_air", "jsbsim_still_air_open_loop"):
        assert rec.entities(f"/map/tracks/{flight}/ep0000") == [f"/map/tracks/{flight}/ep0000"]
    if flies_wind(load_scenario(path)):
        # Same actions, one model ignoring the wind: apart by the wind's drift, 15 m/s x 5 s per decision.
        drift = np.asarray(report["still_air_open_loop"]["position_divergence_m"]["median"])
        np.testing.assert_allclose(drift[1:], 75.0 * np.arange(1, 7), rtol=0.05)
        assert report["episode_winds"][0]["speed_mps"] == pytest.approx(15.0)
        assert report["episode_winds"][0]["from_deg"] == pytest.approx(270.0)
        assert rec.entities("/map/wind/") == [
            "/map/wind/jsbsim/ep0000",
            "/map/wind/jsbsim_open_loop/ep0000",
            "/map/wind/jsbsim_still_air_open_loop/ep0000",
            "/map/wind/kinematic/ep0000",
        ]  # not the still-air flight


def test_the_kinematic_model_flies_the_wind_as_jsbsim_and_still_air_misses_its_drift():
    """The floor: in a steady 15 m/s wind, the kinematic model with the wind stays within 150 m of JSBSim
    after 50 decisions (open loop, median); the still-air model misses the wind's drift, 15 m/s x 20 s x 50
    = 15 km."""
    paper = load_scenario("paper")
    scenario = dataclasses.replace(
        paper,
        wind=Wind((15.0, 15.0), (270.0, 270.0)),
        timing=dataclasses.replace(paper.timing, max_decisions=50),
    )
    if not flies_wind(scenario):
        pytest.skip("the envs do not fly the weather yet (info has no wind_north_mps)")
    comparisons = run_comparison(scenario, BaselineController(scenario), episodes=3, seed=0)
    report = build_report(scenario, "baseline", comparisons, seed=0, wall_s=0.0)
    weather = report["open_loop"]["at_decision"]["50"]
    still_air = report["still_air_open_loop"]["at_decision"]["50"]
    assert weather["episodes"] == still_air["episodes"] == 3
    assert weather["position_m"] <= 150.0
    assert still_air["position_m"] == pytest.approx(15.0 * 20.0 * 50, rel=0.05)
    assert still_air["position_m"] >= 50.0 * weather["position_m"]


def test_bad_episode_count_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["compare", "--episodes", "0", "--out", str(tmp_path / "x"), "--no-record"]) == 2
    err = capsys.readouterr().err
    # One line (the command line may add where to read more after it).
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("flightuq compare: error: --episodes 0: must be at least 1")
