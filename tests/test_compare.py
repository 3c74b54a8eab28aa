"""Fast-vs-fidelity comparison: divergence formulas, open-loop replay, the report and the CLI command."""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flightuq.cli import main
from flightuq.controllers.base import FunctionController
from flightuq.episodes.compare import (
    EpisodeComparison,
    build_report,
    divergence,
    markdown_report,
    run_comparison,
)
from flightuq.episodes.episode import Episode
from flightuq.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def tiny_scenario_file(tmp_path: Path, max_decisions: int = 52) -> Path:
    """paper.toml with 5 s decisions and a step limit, so an episode is quick and ends truncated."""
    text = (ROOT / "scenarios" / "paper.toml").read_text()
    data = tomllib.loads(text)
    assert data["timing"]["decision_interval_s"] == 20.0
    text = text.replace("decision_interval_s = 20.0", "decision_interval_s = 5.0")
    text = text.replace("max_decisions = 800", f"max_decisions = {max_decisions}")
    text = text.replace('name = "paper"', 'name = "tiny"')
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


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
    assert sorted(p.name for p in out.iterdir()) == ["compare.json", "compare.md"]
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


def test_bad_episode_count_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["compare", "--episodes", "0", "--out", str(tmp_path / "x"), "--no-record"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "flightuq compare: error: --episodes 0: must be at least 1"
