"""JSBSim backend: hold quality of flightuq's autopilot per aircraft, guards, determinism, reuse, isolation."""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from flightuq.dynamics.aircraft import BUNDLED_SCENARIO, SUPPORTED_AIRCRAFT
from flightuq.dynamics.jsbsim_fdm import (
    FT_PER_M,
    KT_PER_MPS,
    MAX_BANK_DEG,
    JSBSimDynamics,
    TrimError,
)
from flightuq.dynamics.jsbsim_overlay import check_model, overlay_xml, prepare_model
from flightuq.dynamics.state import FLIGHT_FIELDS
from flightuq.errors import ScenarioError
from flightuq.scenario import load_scenario, parse_scenario

HOLD_DECISIONS = 16  # 16 x 20 s = 320 s of flight


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def scenario_with(name: str, **changes: dict) -> object:
    data = load_scenario(name).to_dict()
    for section, values in changes.items():
        data[section].update(values)
    return parse_scenario(data)


def heading_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def fly(dyn: JSBSimDynamics, changes: np.ndarray, heading: float = -90.0, seed: int = 7) -> np.ndarray:
    """Reset then fly `changes`; rows of (lat, lon, heading, altitude, airspeed, bank) after each step."""
    rows = []
    dyn.reset(0.0, 3.0, heading, seed=seed)
    for c in changes:
        s = dyn.step(np.array([c]))
        rows.append(
            [s.lat_deg[0], s.lon_deg[0], s.heading_deg[0], s.altitude_m[0], s.airspeed_mps[0], s.bank_deg[0]]
        )
    return np.array(rows)


def test_every_supported_aircraft_has_a_bundled_scenario():
    assert set(BUNDLED_SCENARIO) == set(SUPPORTED_AIRCRAFT)
    for model, name in BUNDLED_SCENARIO.items():
        assert load_scenario(name).aircraft.model == model


@pytest.mark.parametrize("model", SUPPORTED_AIRCRAFT)
def test_autopilot_holds_altitude_speed_bank_and_reaches_the_heading(model):
    scenario = load_scenario(BUNDLED_SCENARIO[model])
    ac = scenario.aircraft
    dyn = JSBSimDynamics(scenario)
    state = dyn.reset(0.0, 3.0, 30.0, seed=3)
    assert state.altitude_m[0] == pytest.approx(ac.altitude_m, abs=1.0)
    assert state.airspeed_mps[0] == pytest.approx(ac.airspeed_mps, abs=0.5)
    rng = np.random.default_rng(11)
    changes = rng.uniform(-20.0, 20.0, HOLD_DECISIONS)
    changes[:2] = (20.0, -20.0)  # the largest commands, both ways
    worst = np.zeros(4)
    for change in changes:
        before = state.heading_deg[0]
        state = dyn.step(np.array([change]))
        assert state.failure == [None]
        assert dyn.target_heading_deg == pytest.approx((before + change + 180.0) % 360.0 - 180.0, abs=1e-9)
        p = dyn.peaks
        worst = np.maximum(
            worst,
            [
                p.altitude_error_m * FT_PER_M,
                p.airspeed_error_mps * KT_PER_MPS,
                p.bank_deg,
                heading_error(state.heading_deg[0], dyn.target_heading_deg),
            ],
        )
    assert dyn.sim_time_s >= 300.0
    alt_ft, speed_kt, bank_deg, heading_deg = worst
    assert alt_ft <= 100.0
    assert speed_kt <= 5.0
    assert bank_deg <= ac.bank_limit_deg + 5.0
    assert heading_deg <= 5.0
    # The turns really used the bank the limit allows (a 20 deg change saturates the bank command).
    assert bank_deg >= ac.bank_limit_deg - 5.0


def test_hold_monitors_match_the_state_frame_by_frame():
    # One FDM frame per decision: the interval's peak error is that frame's error. JSBSim updates true
    # airspeed before the systems run, so the airspeed monitor sees the value of the frame's start.
    scenario = scenario_with("paper", timing={"decision_interval_s": 1.0 / 120.0, "fdm_rate_hz": 120.0})
    ac = scenario.aircraft
    dyn = JSBSimDynamics(scenario)
    prev = dyn.reset(0.0, 3.0, 0.0, seed=1)
    max_bank = 0.0
    for _ in range(600):
        # Keep commanding the heading 20 deg right of the start, so the turn goes on across decisions.
        s = dyn.step(
            np.array([heading_error(20.0, prev.heading_deg[0]) * np.sign(20.0 - prev.heading_deg[0])])
        )
        assert dyn.peaks.bank_deg == pytest.approx(abs(s.bank_deg[0]), abs=1e-9)
        assert dyn.peaks.altitude_error_m == pytest.approx(abs(s.altitude_m[0] - ac.altitude_m), abs=1e-6)
        assert dyn.peaks.airspeed_error_mps == pytest.approx(
            abs(prev.airspeed_mps[0] - ac.airspeed_mps), abs=1e-9
        )
        prev = s
        max_bank = max(max_bank, dyn.peaks.bank_deg)
    assert dyn.sim_time_s == pytest.approx(5.0)
    assert max_bank > 20.0  # it was turning


def test_same_seed_and_actions_give_bit_identical_flights_on_fresh_and_reused_fdms():
    changes = np.array([20.0, -13.0, 5.0, -20.0, 0.0])
    a = JSBSimDynamics("paper")
    first = fly(a, changes)
    for heading, seed in ((120.0, 99), (-177.0, 5), (33.3, 1)):  # other flights in between
        fly(a, changes[::-1], heading=heading, seed=seed)
    again = fly(a, changes)
    fresh = fly(JSBSimDynamics("paper"), changes)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)
    assert not np.array_equal(first, fly(a, changes[::-1]))


def test_instances_in_one_process_are_independent():
    a_changes, b_changes = np.array([20.0, 20.0, -5.0]), np.array([-20.0, 0.0, 10.0])
    solo_a = fly(JSBSimDynamics("paper"), a_changes)
    solo_b = fly(JSBSimDynamics("paper-737"), b_changes)
    a, b = JSBSimDynamics("paper"), JSBSimDynamics("paper-737")
    a.reset(0.0, 3.0, -90.0, seed=7)
    b.reset(0.0, 3.0, -90.0, seed=7)
    rows_a, rows_b = [], []
    for ca, cb in zip(a_changes, b_changes, strict=True):
        for dyn, c, rows in ((a, ca, rows_a), (b, cb, rows_b)):
            s = dyn.step(np.array([c]))
            rows.append(
                [
                    s.lat_deg[0],
                    s.lon_deg[0],
                    s.heading_deg[0],
                    s.altitude_m[0],
                    s.airspeed_mps[0],
                    s.bank_deg[0],
                ]
            )
    np.testing.assert_array_equal(np.array(rows_a), solo_a)
    np.testing.assert_array_equal(np.array(rows_b), solo_b)


def test_a_nan_in_the_fdm_ends_with_nan_and_never_leaks_into_the_state():
    dyn = JSBSimDynamics("paper")
    before = dyn.reset(0.0, 3.0, -90.0, seed=1)
    dyn.fdm["fcs/elevator-cmd-norm"] = math.nan
    s = dyn.step(np.array([0.0]))
    assert s.failure == ["nan"]
    for f in FLIGHT_FIELDS:
        assert np.isfinite(getattr(s, f)).all()
        assert getattr(s, f)[0] == getattr(before, f)[0]
    assert dyn.sim_time_s < 1.5  # the interval stopped at the first guard check
    # The FDM recovers on the next reset.
    again = dyn.reset(0.0, 3.0, -90.0, seed=1)
    assert again.failure == [None]
    assert dyn.step(np.array([0.0])).failure == [None]


def test_extreme_bank_ends_with_attitude():
    dyn = JSBSimDynamics("paper")
    dyn.reset(0.0, 3.0, -90.0, seed=1)
    dyn.fdm["flightuq/ap/bank-limit-rad"] = math.radians(89.0)  # a misconfigured autopilot
    dyn.fdm["flightuq/gain/heading-to-bank"] = 30.0
    s = dyn.step(np.array([20.0]))
    assert s.failure == ["attitude"]
    assert dyn.peaks.bank_deg > MAX_BANK_DEG
    assert dyn.sim_time_s < dyn.scenario.timing.decision_interval_s


def test_altitude_loss_ends_with_altitude():
    dyn = JSBSimDynamics("paper")
    dyn.reset(0.0, 3.0, -90.0, seed=1)
    dyn.fdm["flightuq/ap/altitude-target-ft"] = 0.0  # dive
    dyn.fdm["flightuq/gain/climb-limit-fps"] = 60.0
    failures = [dyn.step(np.array([0.0])).failure[0] for _ in range(10)]
    assert "altitude" in failures
    assert failures[: failures.index("altitude")] == [None] * failures.index("altitude")
    assert dyn.fdm["position/h-sl-meters"] < dyn.scenario.aircraft.altitude_m - 290.0


def test_overload_ends_with_overload():
    dyn = JSBSimDynamics("paper")
    dyn.reset(0.0, 3.0, -90.0, seed=1)
    dyn.fdm["flightuq/guard/max-nz"] = 1.05  # a 30 deg banked turn pulls 1.15 g
    assert dyn.step(np.array([20.0])).failure == ["overload"]


def test_the_first_failure_stays_latched_over_later_ones():
    dyn = JSBSimDynamics("paper")
    dyn.reset(0.0, 3.0, -90.0, seed=1)
    dyn.fdm["flightuq/guard/max-nz"] = 1.05
    dyn.step(np.array([20.0]))
    dyn.fdm["flightuq/guard/min-altitude-ft"] = 1e6  # would be "altitude" now
    assert dyn.step(np.array([0.0])).failure == ["overload"]
    assert dyn.reset(0.0, 3.0, -90.0, seed=1).failure == [None]


def test_untrimmable_speed_raises_a_clear_error_quickly():
    dyn = JSBSimDynamics(scenario_with("paper", aircraft={"airspeed_mps": 15.0}))
    with pytest.raises(TrimError, match=r"c172p.*airspeed_mps = 15"):
        dyn.reset(0.0, 3.0, -90.0, seed=1)


def test_unknown_aircraft_names_the_supported_ones():
    with pytest.raises(ScenarioError, match="supported: c172p, 737"):
        check_model("c999")


def test_no_output_no_banner_and_no_files_in_the_working_directory(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    dyn = JSBSimDynamics("paper")
    for _ in range(2):
        dyn.reset(0.0, 3.0, 10.0, seed=2)
        for c in (20.0, -20.0, 5.0):
            dyn.step(np.array([c]))
    JSBSimDynamics(scenario_with("paper", aircraft={"airspeed_mps": 15.0}))  # trim failure chatter too
    with pytest.raises(TrimError):
        JSBSimDynamics(scenario_with("paper", aircraft={"airspeed_mps": 15.0})).reset(0.0, 3.0, 0.0)
    out, err = capfd.readouterr()
    assert (out, err) == ("", "")
    assert os.listdir(tmp_path) == []


def test_overlay_drops_outputs_adds_our_systems_and_points_stock_files_back(tmp_path):
    stock = tmp_path / "stock"
    stock.mkdir()
    (stock / "myap.xml").write_text("<autopilot/>")
    ours = tmp_path / "ours" / "flightuq_autopilot.xml"
    overlay_dir = tmp_path / "cache" / "model"
    xml = (
        b'<?xml version="1.0"?><fdm_config name="m"><system file="GNCUtilities"/><autopilot file="myap"/>'
        b'<flight_control name="fcs"><channel><summer><output>fcs/x</output></summer></channel>'
        b'</flight_control><output name="m.csv" type="CSV"/><output name="localhost" type="SOCKET"/>'
        b'<input port="5137"/>'
        b"</fdm_config>"
    )
    root = ET.fromstring(overlay_xml(xml, stock, overlay_dir, [ours]))
    assert root.findall("output") == [] and root.findall("input") == []
    assert root.find("flight_control/channel/summer/output").text == "fcs/x"  # FCS outputs stay
    tags = [(el.tag, el.get("file")) for el in root]
    assert tags[0] == ("system", "GNCUtilities")  # not in the aircraft folder: left to the systems path
    assert tags[1][0] == "autopilot"
    assert (overlay_dir / tags[1][1]).resolve() == (stock / "myap").resolve()
    assert tags[2][0] == "system"
    assert (overlay_dir / tags[2][1]).resolve() == ours.with_suffix("").resolve()
    assert tags[3][0] == "flight_control"  # our system runs just before the FCS


def test_overlay_of_each_supported_aircraft_is_cached_and_loads_our_systems():
    for model in SUPPORTED_AIRCRAFT:
        paths = prepare_model(model)
        overlay = paths.aircraft_dir / model / f"{model}.xml"
        assert overlay.is_file()
        assert prepare_model(model) == paths  # reused, not rewritten
        root = ET.parse(overlay).getroot()
        assert root.findall("output") == [] and root.findall("input") == []  # no CSV files, no sockets
        files = [el.get("file") for el in root.findall("system")]
        names = [Path(f).name for f in files]
        assert names[-2:] == [f"flightuq_gains_{model}", "flightuq_autopilot"]
        assert not list(Path(paths.aircraft_dir).rglob("*.tmp"))


@pytest.mark.parametrize("model", SUPPORTED_AIRCRAFT)
def test_a_long_weaving_flight_keeps_its_mass_and_its_holds(model):
    # 100 decisions (over half an hour for the c172p): fuel is frozen, so the trim the holds found at the
    # start stays valid (with fuel burning the 737's centre of gravity moved enough to lose control).
    scenario = load_scenario(BUNDLED_SCENARIO[model])
    dyn = JSBSimDynamics(scenario)
    dyn.reset(0.0, 3.0, 0.0, seed=5)
    fuel = dyn.fdm["propulsion/total-fuel-lbs"]
    for k in range(100):
        s = dyn.step(np.array([15.0 if (k // 4) % 2 else -15.0]))
        assert s.failure == [None]
        assert dyn.peaks.altitude_error_m * FT_PER_M <= 100.0
        assert dyn.peaks.airspeed_error_mps * KT_PER_MPS <= 5.0
    assert dyn.fdm["propulsion/total-fuel-lbs"] == fuel
