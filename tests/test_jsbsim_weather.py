"""JSBSim backend in weather: steady wind from the first frame, seeded Dryden turbulence, zones, still air."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightuq.dynamics.jsbsim_fdm import FT_PER_M, JSBSimDynamics
from flightuq.dynamics.state import FLIGHT_FIELDS
from flightuq.dynamics.weather import wind_towards
from flightuq.geodesy import forward, inverse
from flightuq.scenario import Scenario, load_scenario, parse_scenario

MPS_PER_FPS = 0.3048


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def paper_with(severity: int = 0, zones: tuple[dict, ...] = (), wind_mps: float = 0.0) -> Scenario:
    data = load_scenario("paper").to_dict()
    data["turbulence"]["severity"] = severity
    data["turbulence_zones"] = list(zones)
    data["wind"] = {"speed_mps": [0.0, wind_mps], "from_deg": [0.0, 360.0]}
    return parse_scenario(data)


def fly(
    dyn: JSBSimDynamics,
    changes: list[float],
    seed: int,
    wind: tuple[float, float] | None,
    heading: float = -90.0,
) -> np.ndarray:
    """Reset then fly; rows of every state field after each decision."""
    dyn.reset(0.0, 3.0, heading, seed=seed, wind=wind)
    rows = []
    for c in changes:
        s = dyn.step(np.array([c]), [0.1, 0.5, 0.9, 0.3])  # the kinematic model's draws: ignored
        assert s.failure == [None]
        rows.append([getattr(s, f)[0] for f in (*FLIGHT_FIELDS, "track_deg", "turbulence_level")])
    return np.array(rows)


def air_plus_wind_error(dyn: JSBSimDynamics, wind: tuple[float, float]) -> float:
    """|ground velocity - (true airspeed along the heading + wind)| (m/s, horizontal) at the FDM's state."""
    fdm = dyn.fdm
    psi, tas = math.radians(fdm["attitude/psi-deg"]), fdm["velocities/vtrue-fps"] * MPS_PER_FPS
    north = fdm["velocities/v-north-fps"] * MPS_PER_FPS - (tas * math.cos(psi) + wind[0])
    east = fdm["velocities/v-east-fps"] * MPS_PER_FPS - (tas * math.sin(psi) + wind[1])
    return math.hypot(north, east)


def test_wind_is_there_from_the_first_frame_and_ground_velocity_is_air_velocity_plus_wind():
    dyn = JSBSimDynamics(paper_with(wind_mps=20.0))
    calm_start = dyn.reset(0.0, 3.0, -90.0, seed=3)
    dyn.step(np.array([0.0]))
    calm = dyn.peaks
    wind = wind_towards(15.0, 225.0)  # from the south-west: a tail- and crosswind for a westbound flight
    s = dyn.reset(0.0, 3.0, -90.0, seed=3, wind=wind)
    assert dyn.fdm["atmosphere/wind-north-fps"] == pytest.approx(wind[0] * FT_PER_M, abs=1e-9)
    assert dyn.fdm["atmosphere/wind-east-fps"] == pytest.approx(wind[1] * FT_PER_M, abs=1e-9)
    assert (s.wind_north_mps[0], s.wind_east_mps[0]) == pytest.approx(wind, abs=1e-12)
    assert s.airspeed_mps[0] == pytest.approx(
        calm_start.airspeed_mps[0], abs=1e-3
    )  # trimmed at TAS, in the air
    assert air_plus_wind_error(dyn, wind) < 0.01
    # Ground track of (0, -50) + (10.6, 10.6): 12.0 deg right of due west.
    expected_track = math.degrees(math.atan2(-50.0 + wind[1], wind[0]))
    assert s.track_deg[0] == pytest.approx(expected_track, abs=0.01)
    # No transient: the first decision holds altitude and airspeed as well as in calm air.
    s = dyn.step(np.array([0.0]))
    assert dyn.peaks.altitude_error_m <= calm.altitude_error_m + 0.01
    assert dyn.peaks.airspeed_error_mps <= calm.airspeed_error_mps + 0.01
    assert dyn.peaks.bank_deg <= calm.bank_deg + 0.05
    assert air_plus_wind_error(dyn, wind) < 0.01
    assert s.heading_deg[0] == pytest.approx(-90.0, abs=0.05)  # it flies its heading, drifting with the wind
    assert s.track_deg[0] == pytest.approx(expected_track, abs=0.05)
    s = dyn.step(np.array([20.0]))  # and after a turn
    assert air_plus_wind_error(dyn, wind) < 0.01
    assert s.turbulence_level[0] == 0


def test_a_headwind_shortens_a_decision_by_wind_times_interval_and_a_crosswind_drifts_it():
    dyn = JSBSimDynamics(paper_with(wind_mps=20.0))
    interval = dyn.scenario.timing.decision_interval_s
    ends = {}
    for name, wind in (
        ("calm", None),
        ("head", wind_towards(15.0, 270.0)),
        ("cross", wind_towards(15.0, 180.0)),
    ):
        start = dyn.reset(0.0, 3.0, -90.0, seed=3, wind=wind)
        s = dyn.step(np.array([0.0]))
        dist, az = inverse(start.lat_deg, start.lon_deg, s.lat_deg, s.lon_deg)
        ends[name] = (float(dist[0]), float(az[0]))
    calm, head, cross = ends["calm"], ends["head"], ends["cross"]
    assert calm[0] == pytest.approx(50.0 * interval, abs=1.0)
    assert calm[0] - head[0] == pytest.approx(15.0 * interval, abs=1.0)
    # A southerly blows it 15 x 20 m north of its westward path (to the right).
    along = cross[0] * math.cos(math.radians(cross[1] + 90.0))
    right = cross[0] * math.sin(math.radians(cross[1] + 90.0))
    assert along == pytest.approx(calm[0], abs=1.0)
    assert right == pytest.approx(15.0 * interval, abs=1.0)


def test_same_seed_gives_the_same_turbulent_episode_on_a_reused_fdm_and_other_seeds_differ():
    scenario = paper_with(severity=4, wind_mps=10.0)
    changes = [20.0, -13.0, 0.0]
    dyn = JSBSimDynamics(scenario)
    a = fly(dyn, changes, seed=1, wind=(3.0, -4.0))
    b = fly(dyn, changes[::-1], seed=2, wind=(-5.0, 1.0), heading=40.0)
    a_again = fly(dyn, changes, seed=1, wind=(3.0, -4.0))
    np.testing.assert_array_equal(a, a_again)
    np.testing.assert_array_equal(a, fly(JSBSimDynamics(scenario), changes, seed=1, wind=(3.0, -4.0)))
    assert (a[:, 7] == 4).all()
    other = fly(dyn, changes, seed=3, wind=(3.0, -4.0))
    # Turbulence, not the commands, moves the heading by degrees per decision at level 4.
    assert np.abs(other[:, 2] - a[:, 2]).max() > 0.5
    assert not np.array_equal(b, a)


def test_a_zone_turns_turbulence_on_inside_and_off_outside():
    # A 1.5 km zone centred 4 km west of the start: a westbound flight (1 km per decision) enters it in
    # decision 3 and leaves it in decision 6.
    lat, lon, _ = forward(0.0, 3.0, -90.0, 4000.0)
    zone = {"lat_deg": float(lat), "lon_deg": float(lon), "radius_m": 1500.0, "severity": 4}
    dyn = JSBSimDynamics(paper_with(zones=(zone,)))
    start = dyn.reset(0.0, 3.0, -90.0, seed=5)
    assert start.turbulence_level[0] == 0
    assert dyn.fdm["atmosphere/turb-type"] == 0
    levels, types = [], []
    for _ in range(7):
        s = dyn.step(np.array([0.0]))
        assert s.failure == [None]
        levels.append(int(s.turbulence_level[0]))
        types.append(int(dyn.fdm["atmosphere/turb-type"]))
    assert levels == [0, 0, 4, 4, 4, 4, 0]
    assert types == [0, 0, 3, 3, 3, 0, 0]  # as the decision ends: inside the zone in 3-5, out again in 6


def test_still_air_is_unchanged_and_writes_no_weather_property():
    dyn = JSBSimDynamics("paper")
    defaults = {
        name: dyn.fdm[name]
        for name in (
            "atmosphere/turb-type",
            "atmosphere/turbulence/milspec/severity",
            "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
        )
    }
    rows = fly(dyn, [20.0, -13.0, 5.0], seed=7, wind=None)
    # The same flight before weather existed (this commit's parent, same machine and JSBSim 1.3.3).
    before = [
        0.005800414202756949,
        2.9737965429032442,
        -78.00172949777874,
        1524.0589739223271,
        50.002314133956055,
    ]
    assert rows[-1, :5].tolist() == pytest.approx(before, rel=1e-12, abs=1e-12)
    np.testing.assert_array_equal(
        rows, fly(JSBSimDynamics("paper"), [20.0, -13.0, 5.0], seed=7, wind=(0.0, 0.0))
    )
    assert {name: dyn.fdm[name] for name in defaults} == defaults
    assert (
        abs(dyn.fdm["atmosphere/wind-north-fps"]) < 1e-9 and abs(dyn.fdm["atmosphere/wind-east-fps"]) < 1e-9
    )
    s = dyn.step(np.array([0.0]))
    assert (s.wind_north_mps[0], s.wind_east_mps[0], s.turbulence_level[0]) == (0.0, 0.0, 0)
    assert s.track_deg[0] == pytest.approx(s.heading_deg[0], abs=0.01)
