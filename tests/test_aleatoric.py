"""Turbulence cells drawn per episode, the weather radar observation and the robust min-max normalisation:
cells from the env's own stream (same seed, same cells; both backends; single = vector env bit for bit), the
radar columns against pyproj's geodesics, fixed zones untouched by cells, a spiked field, bad values one line."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from pyproj import Geod

import flightuq  # noqa: F401
from flightuq.dynamics.weather import CELL_DRAWS, Weather
from flightuq.envs.heading_env import HeadingEnv
from flightuq.envs.vector_env import KinematicVectorEnv
from flightuq.registration import JSBSIM_ID
from flightuq.scenario import ScenarioError, load_scenario, parse_scenario
from flightuq.task.observation import Observer, observation_names

PAPER = load_scenario("paper")
CELLS = load_scenario("paper-cells")
WGS84 = Geod(ellps="WGS84")


def scenario(**tables: object):
    data = PAPER.to_dict()
    for key, value in tables.items():
        data[key] = {**data.get(key, {}), **value} if isinstance(value, dict) else value
    return parse_scenario(data, source="c.toml")


def cell(**keys: object) -> dict:
    return {"lat_deg": [-0.4, 0.4], "lon_deg": [0.4, 2.4], "radius_m": [2e4, 4e4], "severity": [4, 6], **keys}


def test_cells_are_drawn_from_the_env_stream_within_their_ranges():
    s = scenario(turbulence_cells=[cell(probability=0.5), cell()], timing={"max_decisions": 4})
    w = Weather(s)
    assert w.reset_draws == 2 * CELL_DRAWS and w.decision_draws == 4
    u = np.random.default_rng(0).uniform(size=(4000, 2 * CELL_DRAWS))
    drawn = w.episode_cells(u)
    first = u[:, :CELL_DRAWS]
    assert drawn[:, 0, 0] == pytest.approx(-0.4 + 0.8 * first[:, 1])
    assert drawn[:, 0, 2] == pytest.approx(2e4 + 2e4 * first[:, 3])
    present = drawn[:, 0, 3] > 0
    assert np.array_equal(present, first[:, 0] < 0.5)
    levels = drawn[present, 0, 3]
    assert set(np.unique(levels)) == {4.0, 5.0, 6.0}  # whole levels, min and max included
    assert np.array_equal(levels, 4 + np.floor(3 * first[present, 4]))
    assert (drawn[:, 1, 3] > 0).all()  # probability 1: always there
    # same seed, same cells; other seeds, other cells
    env = gym.make("flightuq/HeadingKinematic-v0", scenario=s)
    env.reset(seed=3)
    a = env.unwrapped.state.cells.copy()
    env.reset(seed=4)
    assert not np.array_equal(a, env.unwrapped.state.cells)
    env.reset(seed=3)
    assert np.array_equal(a, env.unwrapped.state.cells)


def test_single_and_vector_envs_fly_the_same_cells_bit_for_bit_through_autoreset():
    s = scenario(
        turbulence_cells=[cell(lon_deg=[2.6, 2.9], radius_m=[2e4, 6e4], severity="severe"), cell()],
        observation={"weather": True},
        wind={"speed_mps": [0.0, 10.0], "from_deg": [0.0, 360.0]},
        timing={"max_decisions": 7},
    )
    m = 3
    vec = KinematicVectorEnv(m, s)
    singles = [HeadingEnv(s) for _ in range(m)]
    obs = vec.reset(seed=20)[0]
    assert np.array_equal(obs, np.stack([e.reset(seed=20 + i)[0] for i, e in enumerate(singles)]))
    rng = np.random.default_rng(2)
    pending = np.zeros(m, bool)
    levels = []
    for _ in range(20):  # three episodes each: the autoreset draws new cells from each aircraft's stream
        actions = rng.uniform(-1, 1, (m, 1)).astype(np.float32)
        obs, reward, term, trunc, info = vec.step(actions)
        for i, env in enumerate(singles):
            if pending[i]:
                single_obs, single_reward = env.reset()[0], 0.0
            else:
                single_obs, single_reward, *_ = env.step(actions[i])
            assert np.array_equal(single_obs, obs[i]) and single_reward == reward[i]
            assert np.array_equal(np.atleast_3d(env.state.cells), vec.state.cells[i : i + 1])
        pending = term | trunc
        levels.append(info["turbulence_level"])
    assert max(np.concatenate(levels)) == 6  # the first cell covers the start (lon 3): flown through


def test_jsbsim_draws_the_same_cells_as_the_kinematic_backend():
    pytest.importorskip("jsbsim")
    kin = gym.make("flightuq/HeadingKinematic-v0", scenario=CELLS)
    fdm = gym.make(JSBSIM_ID, scenario=CELLS)
    obs_k, _ = kin.reset(seed=11)
    obs_j, _ = fdm.reset(seed=11)
    cells = kin.unwrapped.state.cells
    assert cells.shape == (1, 1, 4) and np.array_equal(cells, fdm.unwrapped.state.cells)
    # the same radar columns at the same start (the JSBSim trim moves the aircraft by well under a metre)
    assert obs_j[-8:] == pytest.approx(obs_k[-8:], abs=1e-4)
    fdm.close()


def test_radar_columns_against_pyproj_geodesics():
    near = {"lat_deg": 0.3, "lon_deg": 2.0, "radius_m": 15000.0, "severity": "moderate"}
    big = {"lat_deg": -0.6, "lon_deg": 2.5, "radius_m": 60000.0, "severity": "severe"}
    calm = {
        "lat_deg": 0.0,
        "lon_deg": 2.9,
        "radius_m": 9000.0,
        "severity": "none",
    }  # no turbulence: not shown
    s = scenario(turbulence_zones=[near, big, calm], observation={"weather": True, "weather_zones": 3})
    names = observation_names(s)
    assert names[-12:-8] == [
        f"weather0_{n}" for n in ("edge_distance", "sin_bearing", "cos_bearing", "severity")
    ]
    lat, lon, heading = 0.1, 2.6, -75.0
    obs = Observer(s).observe([lat], [lon], [heading])[0]
    expected = []
    for z in sorted(
        (near, big), key=lambda z: WGS84.inv(lon, lat, z["lon_deg"], z["lat_deg"])[2] - z["radius_m"]
    ):
        azimuth, _, dist = WGS84.inv(lon, lat, z["lon_deg"], z["lat_deg"])
        rel = math.radians(azimuth - heading)
        level = {"moderate": 4, "severe": 6}[z["severity"]]
        expected += [(dist - z["radius_m"]) / 1e5, math.sin(rel), math.cos(rel), level / 7]
    # the big zone's centre is further but its edge nearer: it ranks first
    assert expected[3] == pytest.approx(6 / 7)
    assert obs[-12:-4] == pytest.approx(expected, abs=1e-6)
    assert list(obs[-4:]) == [1.0, 0.0, 0.0, 0.0]  # the third slot: padded
    # inside a zone the edge distance is negative (how deep in)
    inside = Observer(s).observe([0.3], [2.0], [0.0])[0]
    assert inside[-12] == pytest.approx(-0.15, abs=1e-9)


def test_moving_cells_on_the_radar_follow_the_episode_and_grids_see_the_nominal_cells():
    env = gym.make("flightuq/HeadingKinematic-v0", scenario=CELLS)
    obs, _ = env.reset(seed=5)
    c = env.unwrapped.state.cells[0, 0]
    st = env.unwrapped.state
    _, _, dist = WGS84.inv(st.lon_deg, st.lat_deg, c[1], c[0])
    assert obs[-8] == pytest.approx((dist - c[2]) / 1e5, abs=1e-6) and obs[-5] == pytest.approx(c[3] / 7)
    assert list(obs[-4:]) == [1.0, 0.0, 0.0, 0.0]  # one cell trained: the second slot padded
    grid = Observer(CELLS).observe([0.0], [0.0], [0.0])[0]  # nominal: the middle of each range, level 5
    ranges = CELLS.turbulence_cells[0]
    assert ranges.lat_deg == (-1.0, 1.0) and ranges.lon_deg == (0.3, 2.6) and ranges.radius_m == (2e4, 4e4)
    _, _, dist = WGS84.inv(0.0, 0.0, 1.45, 0.0)
    assert grid[-8] == pytest.approx((dist - 30000.0) / 1e5, abs=1e-6) and grid[-5] == pytest.approx(5 / 7)


def test_fixed_zone_scenarios_take_no_cell_draws_and_carry_no_cells():
    storm = load_scenario("paper-storm")
    w = Weather(storm)
    assert w.reset_draws == 0 and not w.cells
    env = KinematicVectorEnv(2, storm)
    env.reset(seed=0)
    assert env.state.cells.shape == (2, 0, 4)
    _, _, _, _, info = env.step(np.zeros((2, 1), np.float32))
    assert np.array_equal(info["turbulence_level"], w.level(info["lat_deg"], info["lon_deg"]))


def test_a_policy_without_the_radar_is_refused_on_a_scenario_with_it():
    from flightuq.controllers.agent import check_scenario_fits
    from flightuq.errors import ConfigError

    class Trained:  # what check_scenario_fits reads of a TrainedAgent
        def __init__(self) -> None:
            self.metadata = {"observation_names": observation_names(PAPER)}
            self.scenario = None
            self.source = Path("runs/still/model.safetensors")

    with pytest.raises(
        ConfigError,
        match=r"^--scenario paper-cells: observations of 16 values \(1 detector, weather radar of 2 zones\); the "
        r"policy of runs/still takes 8 values \(1 detector\)",
    ):
        check_scenario_fits(Trained(), CELLS)


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"turbulence_cells": 1}, "c.toml: key 'turbulence_cells': must be an array of tables"),
        (
            {"turbulence_cells": [cell(lat_deg=[0.5, 0.1])]},
            "key 'turbulence_cells[0].lat_deg': must be [min, max] with min <= max",
        ),
        (
            {"turbulence_cells": [cell(radius_m=[0.0, 1e4])]},
            "key 'turbulence_cells[0].radius_m': must be > 0",
        ),
        ({"turbulence_cells": [cell(severity=[6, 4])]}, "key 'turbulence_cells[0].severity': must be one of"),
        ({"turbulence_cells": [cell(severity="extreme")]}, "key 'turbulence_cells[0].severity': must be one"),
        ({"turbulence_cells": [cell(severity=[1, 2, 3])]}, "key 'turbulence_cells[0].severity': must be one"),
        ({"turbulence_cells": [cell(probability=0.0)]}, "key 'turbulence_cells[0].probability': must be > 0"),
        ({"turbulence_cells": [cell(probability=1.5)]}, "key 'turbulence_cells[0].probability': must be > 0"),
        ({"turbulence_cells": [{"lat_deg": 0.0}]}, "key 'turbulence_cells[0].lon_deg': required"),
        ({"turbulence_cells": [cell(speed=3.0)]}, "key 'turbulence_cells[0].speed': unknown key"),
        ({"observation": {"weather": 1}}, "key 'observation.weather': must be true or false"),
        ({"observation": {"weather_zones": 0}}, "key 'observation.weather_zones': must be >= 1 and <= 8"),
        ({"observation": {"weather_zones": 2.0}}, "key 'observation.weather_zones': must be an integer"),
    ],
)
def test_bad_cell_and_radar_values_are_one_line(tables, message):
    with pytest.raises(ScenarioError) as e:
        scenario(**tables)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_robust_minmax_ignores_one_spike_that_sets_plain_minmax():
    from flightuq.deployment.normalisation import Normaliser, robust_field_range, robust_minmax
    from flightuq.episodes.fields import minmax

    field = np.linspace(1.0, 2.0, 400).reshape(20, 20)
    field[3, 4] = 1000.0  # a detector's core: one cell
    plain, robust = minmax(field), robust_minmax(field)
    assert plain.max() == 1.0 and np.median(plain) < 0.001  # the spike squashes the rest below 0.001
    lo, hi = np.quantile(field, [0.01, 0.99])
    assert robust_field_range(field) == {"min": lo, "max": hi}
    assert robust == pytest.approx((field - lo) / (hi - lo))
    assert np.median(robust) == pytest.approx(0.5, abs=0.02) and robust[3, 4] > 100  # the spike stays high
    assert (robust > 0.6).mean() == pytest.approx(0.4, abs=0.02)  # 0.6 now splits the field, not the spike
    n = Normaliser.from_params("robust-minmax", robust_field_range(field), robust_field_range(field))
    assert n.score(1.5, 2.0)[1] == pytest.approx((2.0 - lo) / (hi - lo))
    assert n.aleatoric.inverse(0.6) == pytest.approx(lo + 0.6 * (hi - lo))


def test_the_baseline_clears_a_radar_cell_by_the_tangent_of_the_largest_radius():
    """A cell 50 deg left of the nose, its edge 10 km off, the goal 10 deg right: with R = 40 km
    (paper-cells' largest) and a 5 km margin the circle about 10 + 40 km off has radius 45 km and the line
    to the goal passes 50 sin 60 = 43.3 km from its centre, so the aim is the tangent asin(45 / 50) = 64.2
    deg right of the centre's bearing (14.2 deg right of the nose); an empty slot or a cell behind changes
    nothing."""
    from flightuq.controllers.baseline import BaselineController

    ctl = BaselineController(CELLS, weather_margin_m=5000.0)
    names = observation_names(CELLS)
    c = names.index("weather0_edge_distance")
    assert ctl.cell_radius_m == 40_000.0 and ctl.radar_columns == [c, c + 4]
    obs = np.zeros(len(names), np.float32)
    goal = math.radians(10.0)  # the goal 10 deg right of the nose
    obs[3], obs[4] = math.sin(goal), math.cos(goal)
    obs[5], obs[7] = 1.0, -1.0  # the detector far behind
    obs[c + 4 : c + 8] = [1.0, 0.0, 0.0, 0.0]  # the second slot empty
    left = math.radians(-50.0)
    obs[c : c + 4] = [10_000.0 / CELLS.observation.distance_scale_m, math.sin(left), math.cos(left), 5 / 7]
    max_change = CELLS.action.max_heading_change_deg
    want = (math.degrees(math.asin(45.0 / 50.0)) - 50.0) / max_change  # right, the goal's side
    assert 0.5 < want < 1.0
    np.testing.assert_allclose(ctl(obs), [want], rtol=1e-5)
    obs[c + 3] = 0.0  # severity 0: an empty slot
    np.testing.assert_allclose(ctl(obs), [10.0 / max_change], rtol=1e-6)
    obs[c + 1 : c + 4] = [0.0, -1.0, 5 / 7]  # the cell behind
    np.testing.assert_allclose(ctl(obs), [10.0 / max_change], rtol=1e-6)


def test_the_baseline_flies_round_the_figure2_cell_that_it_used_to_fly_into():
    from flightuq.controllers.baseline import BaselineController
    from flightuq.deployment.batched import fly_alone_batch

    figure2 = load_scenario("paper-cells-figure2")
    ctl = BaselineController(figure2)
    env = KinematicVectorEnv(16, figure2)
    aware = [e.outcome for e in fly_alone_batch(env, figure2, ctl, seed=0)]
    ctl.radar_columns = []  # blind to the radar: straight through the cell across the route
    blind = [e.outcome for e in fly_alone_batch(env, figure2, ctl, seed=0)]
    env.close()
    assert aware == ["success"] * 16
    assert blind.count("failure") >= 12
