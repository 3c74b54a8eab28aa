"""Weather in scenarios and on the kinematic backend: validation, the wind's drift against the formula, the
turbulence disturbance against its calibration, the observation's wind columns, and single = vector env."""

from __future__ import annotations

import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from scipy.special import ndtri

import flightuq  # noqa: F401
from flightuq.dynamics.kinematic import KinematicModel
from flightuq.dynamics.turbulence import UPSET_REASON, TurbulenceResponse
from flightuq.dynamics.weather import Weather, wind_from, wind_towards, without_weather
from flightuq.geodesy import inverse, wrap_deg
from flightuq.scenario import ScenarioError, load_scenario, parse_scenario
from flightuq.task.observation import Observer, observation_names

KIN = "flightuq/HeadingKinematic-v0"
PAPER = load_scenario("paper")
WEATHER_SCENARIOS = ("paper-wind", "paper-wind-random", "paper-storm")


def scenario(**tables: object):
    data = PAPER.to_dict()
    for key, value in tables.items():
        if isinstance(value, dict):
            data[key] = {**data.get(key, {}), **value}
        else:
            data[key] = value
    return parse_scenario(data, source="w.toml")


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"wind": {"speed_mps": 50.0}}, "key 'wind.speed_mps': must be below aircraft.airspeed_mps = 50"),
        ({"wind": {"speed_mps": [10.0, 60.0]}}, "key 'wind.speed_mps': must be below aircraft.airspeed_mps"),
        ({"wind": {"speed_mps": -1.0}}, "key 'wind.speed_mps': must be >= 0"),
        ({"wind": {"speed_mps": [12.0, 5.0]}}, "key 'wind.speed_mps': must be [min, max] with min <= max"),
        ({"wind": {"from_deg": 400.0}}, "key 'wind.from_deg': must be >= 0 and <= 360"),
        ({"wind": {"gust_mps": 3.0}}, "key 'wind.gust_mps': unknown key; allowed: speed_mps, from_deg"),
        ({"turbulence": {"severity": "extreme"}}, "key 'turbulence.severity': must be one of none, light, "),
        ({"turbulence": {"severity": 9}}, "MIL-F-8785C level 0-7 (got 9)"),
        ({"turbulence": {"severity": 2.5}}, "key 'turbulence.severity': must be one of"),
        ({"observation": {"wind": "yes"}}, "key 'observation.wind': must be true or false"),
        ({"turbulence_zones": 3}, "key 'turbulence_zones': must be an array of tables"),
        (
            {"turbulence_zones": [{"lat_deg": 0.0, "lon_deg": 1.0, "radius_m": 0.0, "severity": "light"}]},
            "key 'turbulence_zones[0].radius_m': must be > 0",
        ),
        (
            {"turbulence_zones": [{"lat_deg": 0.0, "lon_deg": 1.0, "severity": "light"}]},
            "key 'turbulence_zones[0].radius_m': required",
        ),
    ],
)
def test_bad_weather_keys_get_one_line_naming_file_and_key(tables, message):
    with pytest.raises(ScenarioError) as e:
        scenario(**tables)
    line = str(e.value)
    assert line.startswith("w.toml: key '") and message in line and "\n" not in line


def test_scenario_check_rejects_a_bad_weather_file_with_exit_2(tmp_path):
    bad = tmp_path / "storm.toml"
    bad.write_text(
        "[[detectors]]\nlat_deg = 0.0\nlon_deg = 1.5\n[[turbulence_zones]]\nlat_deg = 0.0\nlon_deg = 1.0\n"
        'radius_m = -5.0\nseverity = "severe"\n'
    )
    r = subprocess.run(
        [sys.executable, "-m", "flightuq.cli", "scenario", "check", str(bad)], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert r.stderr.strip().endswith(
        "key 'turbulence_zones[0].radius_m': must be > 0 and <= 1e+06 (got -5.0)"
    )
    assert len(r.stderr.strip().splitlines()) == 1


def test_severity_names_map_onto_milspec_levels_and_the_resolved_file_reads_back():
    s = scenario(
        turbulence={"severity": "light"},
        turbulence_zones=[
            {"lat_deg": 0.0, "lon_deg": 1.0, "radius_m": 9000.0, "severity": "moderate"},
            {"lat_deg": 0.0, "lon_deg": 1.05, "radius_m": 9000.0, "severity": 6},
        ],
    )
    assert s.turbulence.severity == 3 and [z.severity for z in s.turbulence_zones] == [4, 6]
    assert parse_scenario(s.to_dict()) == s


def test_turbulence_level_is_the_most_severe_of_background_and_containing_zones():
    s = scenario(
        turbulence={"severity": "light"},
        turbulence_zones=[
            {"lat_deg": 0.0, "lon_deg": 1.0, "radius_m": 10_000.0, "severity": "moderate"},
            {"lat_deg": 0.0, "lon_deg": 1.1, "radius_m": 10_000.0, "severity": "severe"},
            {"lat_deg": 1.0, "lon_deg": 1.0, "radius_m": 10_000.0, "severity": 1},  # below the background
        ],
    )
    w = Weather(s)
    # 1° of longitude at the equator is 111.3 km: lon 0.95 is 5.6 km from the first zone's centre only,
    # 1.05 is inside both (the severe one wins), 1.15 inside the second only, 1.3 in neither.
    lon = np.array([0.95, 1.05, 1.15, 1.3, 1.0])
    lat = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    assert w.level(lat, lon).tolist() == [4, 6, 6, 3, 3]
    assert w.level(0.0, 1.05) == 6 and isinstance(w.level(0.0, 1.05), int)
    # the zone edge is geodesic: just inside and just outside 10 km from the centre
    inside = 1.0 - (9_990.0 / 111_319.5)
    outside = 1.0 - (10_010.0 / 111_319.5)
    assert w.level(0.0, inside) == 4 and w.level(0.0, outside) == 3


def test_wind_vector_convention_and_round_trip():
    north, east = wind_towards(10.0, 270.0)  # a westerly blows towards the east
    assert north == pytest.approx(0.0, abs=1e-12) and east == pytest.approx(10.0)
    speed, frm = wind_from(*wind_towards(np.array([3.0, 7.0]), np.array([10.0, 200.0])))
    assert speed == pytest.approx([3.0, 7.0]) and frm == pytest.approx([10.0, 200.0])


def test_still_air_scenarios_take_no_weather_draws_and_report_calm():
    assert Weather(PAPER).still_air and Weather(PAPER).reset_draws == 0 == Weather(PAPER).decision_draws
    env = gym.make(KIN)
    _, info = env.reset(seed=3)
    _, _, _, _, info = env.step(np.array([0.5], np.float32))
    assert info["wind_north_mps"] == 0.0 == info["wind_east_mps"] == info["drift_deg"]
    assert info["track_deg"] == info["heading_deg"] and info["turbulence_level"] == 0


def test_a_steady_wind_adds_exactly_wind_times_interval_to_the_ground_path():
    """Same start and command with and without wind: the end points lie wind·T apart, in the wind's direction."""
    windy = load_scenario("paper-wind")
    north, east = wind_towards(15.0, 315.0)
    still, moving = KinematicModel(PAPER), KinematicModel(windy)
    for change in (0.0, 20.0, -13.0):
        a = still.propagate(still.initial_state(0.2, 2.5, -80.0), change)
        b = moving.propagate(moving.initial_state(0.2, 2.5, -80.0, (north, east)), change)
        gap, azimuth = inverse(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        assert gap == pytest.approx(15.0 * windy.timing.decision_interval_s, abs=0.5)
        assert wrap_deg(azimuth - 135.0) == pytest.approx(0.0, abs=0.1)  # from 315° = towards 135°
        assert b.heading_deg == pytest.approx(a.heading_deg, abs=0.01)  # the wind turns nothing
        h = math.radians(b.heading_deg)
        track = math.degrees(math.atan2(50.0 * math.sin(h) + east, 50.0 * math.cos(h) + north))
        assert b.track_deg == pytest.approx(track, abs=1e-9)


def test_reward_is_on_heading_not_track_and_info_reports_the_drift():
    env = gym.make(KIN, scenario="paper-wind")
    env.reset(seed=0, options={"lat_deg": 0.5, "heading_deg": -90.0})
    _, reward, _, _, info = env.step(np.zeros(1, np.float32))
    assert reward == pytest.approx(1.0, abs=1e-6)  # heading due west: full heading reward
    north, east = wind_towards(15.0, 315.0)
    assert (info["wind_north_mps"], info["wind_east_mps"]) == pytest.approx((north, east))
    assert info["drift_deg"] == pytest.approx(wrap_deg(info["track_deg"] - info["heading_deg"]))
    # a north-westerly on a westbound aircraft pushes it left of its heading, i.e. south
    assert info["drift_deg"] == pytest.approx(-math.degrees(math.atan2(10.607, 50.0 - 10.607)), abs=0.05)


def test_a_randomised_wind_is_drawn_per_episode_within_its_ranges_and_from_the_seed():
    env = gym.make(KIN, scenario="paper-wind-random")
    winds = []
    for seed in range(20):
        _, info = env.reset(seed=seed)
        winds.append(wind_from(info["wind_north_mps"], info["wind_east_mps"]))
    speeds, directions = np.array(winds).T
    assert (speeds >= 0.0).all() and (speeds <= 20.0).all() and speeds.std() > 3.0
    assert directions.std() > 60.0
    _, again = env.reset(seed=7)
    assert wind_from(again["wind_north_mps"], again["wind_east_mps"]) == pytest.approx(winds[7])


def test_the_observation_can_opt_in_to_the_wind_relative_to_the_aircraft():
    s = scenario(observation={"wind": True}, wind={"speed_mps": 10.0, "from_deg": 0.0})  # a northerly
    names = observation_names(s)
    assert names[-2:] == ["wind_tail", "wind_right"] and len(names) == len(observation_names(PAPER)) + 2
    env = gym.make(KIN, scenario=s)
    obs, _ = env.reset(seed=0, options={"heading_deg": -90.0})  # flying west in a wind blowing south
    assert env.observation_space.contains(obs)
    assert obs[-2:] == pytest.approx([0.0, -10.0 / 50.0], abs=1e-6)  # no tailwind, 10 m/s to the left
    obs, *_ = env.step(np.zeros(1, np.float32))
    assert obs[-2:] == pytest.approx([0.0, -0.2], abs=1e-4)
    # grids (fields) observe the scenario's nominal wind: the middle of its ranges
    grid = Observer(s).observe([0.0], [2.0], [180.0])
    assert grid[0, -2:] == pytest.approx([1.0 * 10.0 / 50.0, 0.0], abs=1e-6)  # southbound: a tailwind
    # the still-air twin keeps the columns (calm), so one policy flies both
    twin = without_weather(s)
    assert observation_names(twin) == names and Weather(twin).still_air


def test_the_disturbance_is_the_calibrated_spread_times_the_normal_quantile():
    r = TurbulenceResponse.for_scenario(load_scenario("paper-storm"))
    assert r.sd_heading_deg[0] == 0.0 == r.upset_per_decision[0]
    assert (r.sd_heading_deg[1:] > 0).all() and (np.diff(r.sd_heading_deg[1:]) > -1.0).all()
    draws = np.array([[0.9, 0.2, 0.6, 0.999], [0.5, 0.5, 0.5, 0.0]])
    level = np.array([6, 3])
    dh, da, dc, upset = r.disturbance(level, draws)
    assert dh == pytest.approx(r.sd_heading_deg[level] * ndtri(draws[:, 0]))
    assert da == pytest.approx(r.bias_along_m[level] + r.sd_along_m[level] * ndtri(draws[:, 1]))
    assert r.bias_along_m[6] < -10.0  # severe gusts cost the c172p's airspeed hold distance
    assert (
        dc[1] == 0.0
        and da[1] == r.bias_along_m[3]
        and upset.tolist() == [False, r.upset_per_decision[3] > 0.0]
    )
    # the scalar path gives the same numbers as the array path
    assert r.disturbance(6, draws[0].tolist()) == pytest.approx((dh[0], da[0], dc[0], bool(upset[0])))


def test_turbulence_spreads_the_kinematic_flight_and_upsets_at_the_calibrated_rate():
    s = load_scenario("paper-storm")
    model = KinematicModel(s)
    rng = np.random.default_rng(0)
    n = 20_000
    start = model.initial_state(np.zeros(n), np.full(n, 0.7), np.full(n, -90.0), (np.zeros(n), np.zeros(n)))
    end = model.propagate(start, np.zeros(n), rng.random((n, 4)))
    calm = KinematicModel(PAPER).propagate(KinematicModel(PAPER).initial_state(0.0, 0.7, -90.0), 0.0)
    r = model.turbulence
    assert end.turbulence_level.tolist() == [6] * n
    assert np.std(wrap_deg(end.heading_deg - calm.heading_deg)) == pytest.approx(
        r.sd_heading_deg[6], rel=0.05
    )
    upsets = np.mean([f == UPSET_REASON for f in end.failure])
    p = r.upset_per_decision[6]
    assert abs(upsets - p) < 4 * math.sqrt(p * (1 - p) / n) + 1e-9


@pytest.mark.parametrize("name", WEATHER_SCENARIOS)
def test_single_and_vector_env_fly_bit_identical_weather(name):
    n, steps = 4, 120
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (steps, n, 1)).astype(np.float32)
    venv = gym.make_vec(KIN, num_envs=n, vectorization_mode="vector_entry_point", scenario=name)
    singles = [gym.make(KIN, scenario=name) for _ in range(n)]
    vobs, vinfo = venv.reset(seed=10)
    sobs = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    assert np.array_equal(vobs, np.array(sobs))
    done = np.zeros(n, bool)
    for t in range(steps):
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions[t])
        for i, env in enumerate(singles):
            if done[i]:
                obs, _ = env.reset()
                assert np.array_equal(vobs[i], obs)
                continue
            obs, rew, term, _, info = env.step(actions[t, i])
            assert np.array_equal(vobs[i], obs) and vrew[i] == rew and vterm[i] == term
            for key in ("wind_north_mps", "wind_east_mps", "track_deg", "drift_deg", "turbulence_level"):
                assert vinfo[key][i] == info[key], key
        done = vterm | vtrunc


def test_vector_env_state_round_trip_includes_the_weather():
    kwargs = {"num_envs": 3, "vectorization_mode": "vector_entry_point", "scenario": "paper-wind-random"}
    a, b = gym.make_vec(KIN, **kwargs), gym.make_vec(KIN, **kwargs)
    a.reset(seed=5)
    b.reset(seed=99)
    for _ in range(4):
        a.step(np.full((3, 1), 0.3, np.float32))
    assert b.unwrapped.set_state(*a.unwrapped.get_state())
    for _ in range(30):
        ra, rb = a.step(np.full((3, 1), -0.4, np.float32)), b.step(np.full((3, 1), -0.4, np.float32))
        assert np.array_equal(ra[0], rb[0]) and np.array_equal(ra[4]["track_deg"], rb[4]["track_deg"])


def test_fields_over_a_wind_observing_scenario_see_its_nominal_wind():
    from flightuq.episodes.fields import GridObserver

    s = scenario(observation={"wind": True}, wind={"speed_mps": [0.0, 20.0], "from_deg": 90.0})
    grid = GridObserver(s, np.array([0.2]), np.array([2.0, 2.5]), np.array([-90.0, 0.0]))
    want = Observer(s).observe([0.2, 0.2, 0.2, 0.2], [2.0, 2.0, 2.5, 2.5], [-90.0, 0.0, -90.0, 0.0])
    np.testing.assert_allclose(grid.observe(), want, atol=1e-6)
    assert grid.observe()[0, -2] == pytest.approx(10.0 / 50.0)  # westbound in a 10 m/s easterly: tailwind
