"""The kinematic backend and its Gymnasium envs (single and native vector)."""

from __future__ import annotations

import itertools
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flightuq
from flightuq.controllers import BaselineController
from flightuq.dynamics.kinematic import KinematicModel
from flightuq.geodesy import inverse
from flightuq.scenario import load_scenario, parse_scenario

KIN = "flightuq/HeadingKinematic-v0"
PAPER = load_scenario("paper")


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(KIN).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_due_west_flight_reaches_the_goal_when_speed_times_interval_predicts():
    """lat 0.3° keeps clear of the detector; west along it the goal is N(φ)cos φ · 3° away."""
    env = gym.make(KIN)
    env.reset(seed=0, options={"lat_deg": 0.3, "heading_deg": -90.0})
    distance, _ = inverse(0.3, 3.0, 0.3, 0.0)  # the geodesic is ~the parallel over 334 km (< 1 m apart)
    per_decision = PAPER.aircraft.airspeed_mps * PAPER.timing.decision_interval_s
    expected = math.ceil(distance / per_decision)
    n, total = 0, 0.0
    while True:
        _obs, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        n += 1
        total += reward
        if terminated or truncated:
            break
    assert info["outcome"] == "success" and info["success"] and terminated and not truncated
    assert abs(n - expected) <= 1
    assert total == pytest.approx(n * 1.0 + PAPER.reward.success_bonus, abs=0.05 * n)


def test_coordinated_turn_completes_and_its_geometry():
    model = KinematicModel(PAPER)
    start = model.initial_state(0.0, 3.0, -90.0)
    for change in (20.0, -20.0, 7.5):
        end = model.propagate(start, change)
        assert end.heading_deg == pytest.approx(-90.0 + change, abs=1e-6)
        flown, _ = inverse(0.0, 3.0, end.lat_deg, end.lon_deg)
        per_decision = PAPER.aircraft.airspeed_mps * PAPER.timing.decision_interval_s
        assert 0.98 * per_decision < flown < per_decision  # chord of a path of that length
        assert math.copysign(1.0, end.lat_deg) == math.copysign(
            1.0, change
        )  # west, turning right = toward north


def test_turn_direction_and_uniform_model():
    """Heading west, a positive change turns right (toward north); the uniform model ends on the same heading."""
    uniform = parse_scenario(
        {"kinematic": {"turn_model": "uniform"}, "detectors": [{"lat_deg": 0, "lon_deg": 1.5}]}
    )
    for scenario in (PAPER, uniform):
        end = KinematicModel(scenario).propagate(
            KinematicModel(scenario).initial_state(0.0, 3.0, -90.0), 20.0
        )
        assert end.lat_deg > 0.0 and end.heading_deg == pytest.approx(-70.0, abs=1e-6)


def test_scalar_and_array_paths_agree_bit_for_bit():
    """The single env's float path and the vector env's numpy path run the same formulas to the same bits."""
    from flightuq.task.task import Task

    model, task = KinematicModel(PAPER), Task(PAPER)
    rng = np.random.default_rng(0)
    n = 2000
    lat, lon = rng.uniform(-1, 1, n), rng.uniform(0, 3, n)
    hdg, change = rng.uniform(-180, 180, n), rng.uniform(-20, 20, n)
    change[:50] = 0.0  # the straight-flight (θ = 0) branch of sinc
    arrays = model.propagate(model.initial_state(lat, lon, hdg), change)
    scored = task.evaluate(arrays, np.ones(n, int), np.full(n, 0.5))
    for k in range(0, n, 7):
        one = model.propagate(
            model.initial_state(float(lat[k]), float(lon[k]), float(hdg[k])), float(change[k])
        )
        assert (one.lat_deg, one.lon_deg, one.heading_deg) == (
            arrays.lat_deg[k],
            arrays.lon_deg[k],
            arrays.heading_deg[k],
        )
        step = task.evaluate(one, 1, 0.5)
        assert (step.reward, step.context.p_d) == (scored.reward[k], scored.context.p_d[k])
        np.testing.assert_array_equal(step.observation, scored.observation[k])


def test_truncation_is_not_termination():
    scenario = parse_scenario({"timing": {"max_decisions": 5}, "detectors": [{"lat_deg": 0, "lon_deg": 1.5}]})
    env = gym.make(KIN, scenario=scenario)
    env.reset(seed=1, options={"heading_deg": 0.0})
    for _ in range(4):
        _, _, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        assert not (terminated or truncated)
    _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
    assert truncated and not terminated and info["outcome"] == "truncated"


def _episode(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, te, tr, _ = env.step(a)
        out.append(np.append(obs, r))
        if te or tr:
            break
    return out


def test_same_seed_same_episode_other_seed_other_start():
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 1)).astype(np.float32)
    a = _episode(gym.make(KIN), 7, actions)
    b = _episode(gym.make(KIN), 7, actions)
    c = _episode(gym.make(KIN), 8, actions)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def _row(info: dict, i: int, keys) -> dict:
    """Aircraft i's values of a vector env's info, under the single env's keys (nested dicts too)."""
    return {
        k: _row(info[k], i, [n for n in info[k] if not n.startswith("_")])
        if isinstance(info[k], dict)
        else info[k][i].item()
        for k in keys
    }


def _masked(info: dict, i: int) -> dict:
    """Aircraft i's outcome and failure reason from a vector env's info, where their masks hold."""
    return {k: info[k][i] for k in ("outcome", "failure") if k in info and info["_" + k][i]}


@pytest.mark.parametrize("name", ["paper", "paper-storm"])
def test_vector_env_equals_single_envs_with_autoreset(name):
    """M aircraft in one vector env == M single envs seeded seed+i, bit for bit, across episode ends:
    observations, rewards, every per-decision key of the single env's info (reward_terms too), and the
    outcome and failure reason (masked keys) where an episode ends; paper-storm's ends in upsets too."""
    m, steps, seed = 6, 700, 100
    scenario = load_scenario(name)
    ctl = BaselineController(scenario)
    rng = np.random.default_rng(5)
    venv = gym.make_vec(KIN, num_envs=m, vectorization_mode="vector_entry_point", scenario=scenario)
    assert isinstance(venv.unwrapped, flightuq.envs.vector_env.KinematicVectorEnv)
    obs, info = venv.reset(seed=seed)
    v_obs, v_rew, v_done, v_info, actions = [obs], [], [], [info], []
    for _ in range(steps):
        # mostly the baseline (episodes end: success or detection), with noise so trajectories differ
        act = np.clip(ctl(obs) + rng.normal(0, 0.3, (m, 1)), -1, 1).astype(np.float32)
        obs, r, te, tr, info = venv.step(act)
        actions.append(act)
        v_obs.append(obs)
        v_rew.append(r)
        v_done.append(te | tr)
        v_info.append(info)
    assert np.array(v_done).sum() >= m  # every aircraft finished at least one episode
    upsets = sum(int(info.get("_failure", np.zeros(m, bool)).sum()) for info in v_info)
    assert (upsets > 0) == (name == "paper-storm")
    for i in range(m):
        env = gym.make(KIN, scenario=scenario)
        obs, info = env.reset(seed=seed + i)
        keys = [k for k in info if k not in ("outcome", "failure")]
        assert {"sim_time_s", "altitude_m", "airspeed_mps", "bank_deg", "reward_terms"} <= set(keys)
        np.testing.assert_array_equal(obs, v_obs[0][i])
        assert _row(v_info[0], i, keys) == {k: info[k] for k in keys}
        done = False
        for t in range(steps):
            if done:
                obs, info = env.reset()
                reward, done = 0.0, False
            else:
                obs, reward, te, tr, info = env.step(actions[t][i])
                done = te or tr
                assert done == v_done[t][i]
            np.testing.assert_array_equal(obs, v_obs[t + 1][i])
            assert reward == v_rew[t][i]
            assert _row(v_info[t + 1], i, keys) == {k: info[k] for k in keys}
            assert _masked(v_info[t + 1], i) == {k: info[k] for k in ("outcome", "failure") if k in info}


def test_vector_info_arrays_are_never_reused_by_later_steps():
    """An info kept (as a batched loop keeps every step's) is not written by later steps and resets: no
    array of one step's info shares memory with another step's."""
    venv = gym.make_vec(KIN, num_envs=64, vectorization_mode="vector_entry_point")
    infos = [venv.reset(seed=0)[1]]
    for t in range(400):  # long enough for aircraft to end episodes and be reset
        infos.append(venv.step(np.full((64, 1), 0.3 if t % 50 < 25 else -0.3, np.float32))[4])
    assert infos[-1]["_outcome"].any() or any(i["_outcome"].any() for i in infos[1:])
    for a, b in itertools.pairwise(infos):
        for key, value in a.items():
            if isinstance(value, np.ndarray) and value.dtype == np.float64:
                assert not np.shares_memory(value, b[key]), key
    np.testing.assert_array_equal(infos[3]["sim_time_s"], 3 * PAPER.timing.decision_interval_s)


def test_vector_env_refuses_a_render_mode():
    with pytest.raises(flightuq.errors.ConfigError, match="native vector env does not render; allowed: None"):
        gym.make_vec(KIN, num_envs=2, vectorization_mode="vector_entry_point", render_mode="rgb_array")


def test_vector_info_reports_outcomes_with_masks():
    venv = gym.make_vec(KIN, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0, options=None)
    ctl = BaselineController(PAPER)
    obs, _ = venv.reset(seed=0)
    seen = set()
    for _ in range(400):
        obs, _r, te, tr, info = venv.step(ctl(obs))
        ended = te | tr
        np.testing.assert_array_equal(info["_outcome"], ended)
        seen.update(info["outcome"][ended])
        assert info["p_d"].shape == (3,)
    assert "success" in seen


@pytest.mark.parametrize("bad", [[0, 1], [0, 1, 2, 3]])
def test_vector_reset_rejects_wrong_seed_count(bad):
    venv = gym.make_vec(KIN, num_envs=3, vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match="needs 3 seeds"):
        venv.reset(seed=bad)


def test_baseline_controller_succeeds_on_the_paper_task():
    m = 100
    venv = gym.make_vec(KIN, num_envs=m, vectorization_mode="vector_entry_point")
    ctl = BaselineController(PAPER)
    obs, _ = venv.reset(seed=0)
    done = np.zeros(m, bool)
    outcomes = []
    while not done.all():
        obs, _, te, tr, info = venv.step(ctl(obs))
        outcomes += list(info["outcome"][(te | tr) & ~done])
        done |= te | tr
    assert outcomes.count("success") >= 95


def test_two_detectors_and_a_start_box():
    """gauntlet.toml: starts spread over the box, p_d combines both detectors, the baseline threads them."""
    scenario = load_scenario("gauntlet")
    venv = gym.make_vec(KIN, num_envs=40, vectorization_mode="vector_entry_point", scenario=scenario)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (40, 11)
    lats = info["lat_deg"]
    assert lats.min() >= -0.2 and lats.max() <= 0.2 and lats.std() > 0.05
    ctl = BaselineController(scenario)
    done, outcomes = np.zeros(40, bool), []
    while not done.all():
        obs, _, te, tr, info = venv.step(ctl(obs))
        outcomes += list(info["outcome"][(te | tr) & ~done])
        done |= te | tr
    assert outcomes.count("success") >= 34


def test_reset_options_set_the_start_and_unknown_ones_are_refused():
    env = gym.make(KIN)
    _, info = env.reset(seed=0, options={"lat_deg": 0.25, "lon_deg": 2.0, "heading_deg": 45.0})
    assert (info["lat_deg"], info["lon_deg"], info["heading_deg"]) == (0.25, 2.0, 45.0)
    with pytest.raises(
        flightuq.errors.ConfigError, match=r"reset options \['speed'\]: unknown; allowed: lat_deg"
    ):
        env.reset(options={"speed": 3})
