"""Scenario files: bundled ones load by name, and every kind of bad file gets its one-line message."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from flightuq.errors import ScenarioError
from flightuq.scenario import bundled_scenarios, load_scenario, parse_scenario, schema
from flightuq.scenario_warnings import scenario_warnings

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def test_paper_scenario_is_the_papers_task():
    s = load_scenario("paper")
    assert (s.start.lat_deg, s.start.lon_deg, s.start.heading_deg) == (
        (0.0, 0.0),
        (3.0, 3.0),
        (-180.0, 180.0),
    )
    assert [(d.lat_deg, d.lon_deg, d.range_m) for d in s.detectors] == [(0.0, 1.5, 10_000.0)]
    assert (s.goal.line, s.goal.at_deg, s.goal.direction, s.goal.heading_deg) == (
        "meridian",
        0.0,
        "west",
        -90.0,
    )
    assert s.action.max_heading_change_deg == 20.0
    assert s.reward.heading_scale_deg == 60.0
    assert s.reward.success_bonus > 0 and s.reward.detection_penalty > 0
    strict = load_scenario("paper-strict")
    assert strict.reward.success_bonus == 0.0 and strict.reward.detection_penalty == 0.0


@pytest.mark.parametrize("name", bundled_scenarios())
def test_bundled_scenarios_are_flyable(name):
    """A full heading change fits in one decision at the bank limit (after the roll-in lag), and a straight
    flight to the goal takes 100-400 decisions, inside the step limit (the exploration study's near rungs,
    sparse-0.5 at 56, are short on purpose: a goal a random policy reaches by chance)."""
    s = load_scenario(name)
    turn_rate = math.degrees(
        9.80665 * math.tan(math.radians(s.aircraft.bank_limit_deg)) / s.aircraft.airspeed_mps
    )
    assert s.kinematic.turn_lag_s + s.action.max_heading_change_deg / turn_rate < s.timing.decision_interval_s
    lat = sum(s.start.lat_deg) / 2
    distance = 111_319.49 * math.cos(math.radians(lat)) * abs(sum(s.start.lon_deg) / 2 - s.goal.at_deg)
    decisions = distance / (s.aircraft.airspeed_mps * s.timing.decision_interval_s)
    assert (50 if name.startswith("sparse-") else 100) <= decisions <= 400
    assert decisions < s.timing.max_decisions


def test_path_and_name_give_the_same_scenario():
    assert load_scenario(PAPER) == load_scenario("paper")


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


DET = "\n[[detectors]]\nlat_deg = 0.0\nlon_deg = 1.5\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[aircraft]\nwingspan = 3" + DET,
            "key 'aircraft.wingspan': unknown key; allowed: model, altitude_m",
        ),
        (
            "[aircraft]\nairspeed_mps = 'fast'" + DET,
            "key 'aircraft.airspeed_mps': must be a number (got 'fast')",
        ),
        (
            "[aircraft]\nairspeed_mps = -5.0" + DET,
            "key 'aircraft.airspeed_mps': must be > 0 and <= 300 (got -5.0)",
        ),
        (
            "[aircraft]\nairspeed_mps = nan" + DET,
            "key 'aircraft.airspeed_mps': must be a finite number (got nan)",
        ),
        ("[aircraft]\nmodel = 'spitfire'" + DET, "key 'aircraft.model': must be one of c172p"),
        (
            "[reward]\ndetection_penalty_charge = 'always'" + DET,
            "key 'reward.detection_penalty_charge': must be one of on_detection, expected (got 'always')",
        ),
        ("[start]\nlat_deg = 95.0" + DET, "key 'start.lat_deg': must be >= -89 and <= 89 (got (95.0, 95.0))"),
        (
            "[start]\nheading_deg = [10.0, -10.0]" + DET,
            "key 'start.heading_deg': must be [min, max] with min <= max",
        ),
        ("[timing]\nmax_decisions = 1.5" + DET, "key 'timing.max_decisions': must be an integer (got 1.5)"),
        ("detectors = []", "key 'detectors': at least one detector is required"),
        ("name = 'x'", "key 'detectors': required: at least one [[detectors]] table"),
        ("[[detectors]]\nlat_deg = 0.0", "key 'detectors[0].lon_deg': required (detector longitude)"),
        (
            "[goal]\nline = 'meridian'\ndirection = 'north'" + DET,
            "key 'goal.direction': for a meridian goal line one of west, east (got 'north')",
        ),
        ("speed = 3" + DET, "key 'speed': unknown key; allowed top-level keys are"),
        ("[aircraft\nmodel = 'c172p'", "not valid TOML"),
    ],
)
def test_bad_files_name_file_key_and_allowed(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    line = str(e.value)
    assert line.startswith(str(path) + ": ")
    assert message in line
    assert "\n" not in line


def test_missing_file_and_unknown_name():
    with pytest.raises(ScenarioError, match=r"nope\.toml: no such scenario file"):
        load_scenario("nope.toml")
    with pytest.raises(ScenarioError, match=r"^no-such-name: unknown scenario; bundled ones are ") as e:
        load_scenario("no-such-name")
    assert all(name in str(e.value) for name in ("paper,", "paper-strict", "gauntlet"))


def test_schema_defaults_validate_and_cover_every_field():
    zone = {"lat_deg": 0.0, "lon_deg": 1.0, "radius_m": 5000.0, "severity": "light"}
    cell = {"lat_deg": [0.0, 0.5], "lon_deg": 1.0, "radius_m": [5000.0, 9000.0], "severity": ["light", 6]}
    s = parse_scenario(
        {
            "detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}],
            "turbulence_zones": [zone],
            "turbulence_cells": [cell],
        }
    )
    resolved = s.to_dict()
    assert parse_scenario(resolved) == s  # the resolved form reads back as the same scenario
    assert s.turbulence_cells[0].severity == (3, 6) and s.turbulence_cells[0].lon_deg == (1.0, 1.0)
    for section, keys in schema().items():
        if section in ("detectors", "turbulence_zones", "turbulence_cells"):
            assert set(resolved[section][0]) == {k.name for k in keys}
        else:
            assert set(resolved[section]) == {k.name for k in keys}


def test_cli_check_prints_resolved_scenario_and_exits_2_on_bad_file(tmp_path):
    ok = subprocess.run(
        [sys.executable, "-m", "flightuq.cli", "scenario", "check", "paper"], capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    assert "[aircraft]" in ok.stdout and 'model = "c172p"' in ok.stdout
    bad = _write(tmp_path, "[aircraft]\nairspeed_mps = -5.0" + DET)
    out = subprocess.run(
        [sys.executable, "-m", "flightuq.cli", "scenario", "check", str(bad)], capture_output=True, text=True
    )
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "aircraft.airspeed_mps" in out.stderr and "Traceback" not in out.stderr


def test_a_file_that_is_not_utf8_is_one_line_naming_it(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'name = "caf\xe9"\n[[detectors]]\nlat_deg = 0.0\nlon_deg = 1.5\n')
    with pytest.raises(
        ScenarioError,
        match=r"latin1\.toml: not UTF-8 text \(byte 11: invalid continuation byte\); allowed: a UTF-8 text file$",
    ):
        load_scenario(bad)


def test_a_minimal_scenario_gets_the_calibrated_and_bundled_defaults():
    """No silent zero lag or noisy penalty: the turn lag calibrated for the aircraft, the penalty as in the
    bundled scenarios."""
    c172 = parse_scenario({"detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}]})
    jet = parse_scenario(
        {"aircraft": {"model": "737", "airspeed_mps": 140.0}, "detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}]}
    )
    assert c172.kinematic.turn_lag_s == load_scenario("paper").kinematic.turn_lag_s == 1.1
    assert jet.kinematic.turn_lag_s == load_scenario("paper-737").kinematic.turn_lag_s == 2.1
    assert (c172.reward.detection_penalty, c172.reward.detection_penalty_charge) == (200.0, "expected")
    assert parse_scenario(c172.to_dict()) == c172


@pytest.mark.parametrize(
    ("start", "direction"),
    [
        ({"lon_deg": -0.5}, "west"),
        ({"lon_deg": [-1.0, 0.0]}, "west"),
        ({"lon_deg": 0.0}, "west"),
        ({}, "east"),
    ],
)
def test_a_start_on_or_past_the_goal_line_is_an_error(start, direction):
    with pytest.raises(ScenarioError, match=r"^s\.toml: key 'start': the start box lies on or past the goal"):
        parse_scenario(
            {
                "start": start,
                "goal": {"direction": direction},
                "detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}],
            },
            source="s.toml",
        )


def test_scenario_check_warns_of_a_detector_on_the_start_and_still_passes(tmp_path):
    path = tmp_path / "hot.toml"
    path.write_text("[[detectors]]\nlat_deg = 0.0\nlon_deg = 3.05\n")
    r = subprocess.run(
        [sys.executable, "-m", "flightuq.cli", "scenario", "check", str(path)], capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.startswith(f"# {path}: valid")
    assert r.stderr.strip() == (
        f"flightuq scenario: warning: {path}: detectors[0] is 5.6 km from the start box, inside its range_m: "
        "p_d up to 73% at the first decision"
    )
    assert not scenario_warnings(load_scenario("paper"))
    partly = parse_scenario(
        {"start": {"lon_deg": [-1.0, 2.0]}, "detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}]}
    )
    assert scenario_warnings(partly)[0].startswith("part of the start box lies on or past the goal line")


def _ring(**start):
    data = load_scenario("paper").to_dict()
    data["start"] = {**data["start"], "lat_deg": 0.0, "lon_deg": 1.5, **start}
    return parse_scenario(data, source="ring.toml")


def test_a_ring_start_lies_between_its_radii_at_every_bearing_the_same_on_single_and_vector_envs():
    import gymnasium as gym
    import numpy as np

    from flightuq.geodesy import inverse
    from flightuq.registration import KINEMATIC_ID, make_vector_env

    scenario = _ring(radius_m=[15_000.0, 35_000.0])
    env = make_vector_env(KINEMATIC_ID, 400, scenario)
    _, info = env.reset(seed=3)
    env.close()
    distance, bearing = inverse(np.zeros(400), np.full(400, 1.5), info["lat_deg"], info["lon_deg"])
    assert distance.min() >= 15_000.0 - 1e-6 and distance.max() <= 35_000.0 + 1e-6
    # Uniform over the ring's area: the median radius is sqrt((r0^2 + r1^2) / 2) = 26.9 km.
    assert abs(np.median(distance) - 26_926.0) < 1_500.0
    assert np.histogram(bearing, bins=4, range=(-180, 180))[0].min() > 70
    single = gym.make(KINEMATIC_ID, scenario=scenario)
    _, first = single.reset(seed=3 + 5)
    assert (first["lat_deg"], first["lon_deg"]) == (info["lat_deg"][5], info["lon_deg"][5])


def test_a_ring_needs_a_point_centre():
    with pytest.raises(
        ScenarioError, match=r"^ring\.toml: key 'start\.radius_m': a ring is drawn around one"
    ):
        _ring(radius_m=[1.0, 2.0], lat_deg=[0.0, 1.0])
