"""`flightuq/HeadingJSBSim-v0`: the shared task contract on JSBSim, failures, determinism, vector workers."""

from __future__ import annotations

import math
import os

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flightuq  # noqa: F401 (registers the ids)
from flightuq.envs.heading_env import HeadingEnv
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID

ACTIONS = np.array([[1.0], [-0.4], [0.25], [-1.0], [0.0], [0.7]], dtype=np.float32)


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def rollout(env: gym.Env, seed: int, actions: np.ndarray = ACTIONS) -> list:
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return out


def test_check_env_passes():
    env = gym.make(JSBSIM_ID, scenario="paper")
    check_env(env.unwrapped, skip_render_check=True)


def test_spaces_and_action_mapping_match_the_kinematic_env():
    jsb, kin = gym.make(JSBSIM_ID, scenario="paper"), gym.make(KINEMATIC_ID, scenario="paper")
    assert jsb.observation_space == kin.observation_space
    assert jsb.action_space == kin.action_space
    jsb.reset(seed=1)
    dyn = jsb.unwrapped.dynamics
    before = jsb.unwrapped.state.heading_deg[0]
    _, _, _, _, info = jsb.step(np.array([0.5], dtype=np.float32))
    assert dyn.target_heading_deg == pytest.approx((before + 10.0 + 180.0) % 360.0 - 180.0, abs=1e-9)
    assert abs((info["heading_deg"] - dyn.target_heading_deg + 180.0) % 360.0 - 180.0) < 5.0


def test_same_seed_same_actions_bit_identical_and_other_seed_differs():
    a = rollout(gym.make(JSBSIM_ID, scenario="paper"), seed=5)
    env = gym.make(JSBSIM_ID, scenario="paper")
    rollout(env, seed=8)  # an episode in between on the same FDM
    b = rollout(env, seed=5)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1:-1] == y[1:-1]
        assert x[-1] == y[-1]
    c = rollout(env, seed=6)
    assert not np.array_equal(a[0][0], c[0][0])


def test_identical_states_give_identical_task_results_on_both_backends():
    """Replay JSBSim's states through the kinematic env's task: same observation, reward and ends."""
    jsb = gym.make(JSBSIM_ID, scenario="paper").unwrapped
    kin = gym.make(KINEMATIC_ID, scenario="paper").unwrapped
    states = []

    class Replay:
        """Dynamics that hands back JSBSim's recorded states and keeps the commanded changes."""

        n = 1

        def __init__(self) -> None:
            self.changes: list[float] = []

        def reset(self, *args, **kwargs):
            self.changes = []
            return states[0]

        def step(self, change):
            self.changes.append(float(np.asarray(change).flat[0]))
            return states[len(self.changes)]

    replay = Replay()
    obs_j, info_j = jsb.reset(seed=4)
    states.append(jsb.state)
    jsb_steps = []
    for a in ACTIONS:
        step = jsb.step(a)
        states.append(jsb.state)
        jsb_steps.append(step)
    kin.dynamics = replay
    obs_k, info_k = kin.reset(seed=4)
    np.testing.assert_array_equal(obs_j, obs_k)
    assert info_j == info_k
    for a, (obs, reward, terminated, truncated, info) in zip(ACTIONS, jsb_steps, strict=True):
        obs2, reward2, terminated2, truncated2, info2 = kin.step(a)
        np.testing.assert_array_equal(obs, obs2)
        assert (reward, terminated, truncated, info) == (reward2, terminated2, truncated2, info2)
    assert replay.changes == pytest.approx(list(ACTIONS[:, 0] * 20.0))


def test_a_nan_ends_the_episode_as_a_failure_with_a_finite_observation():
    env = gym.make(JSBSIM_ID, scenario="paper")
    env.reset(seed=2)
    env.unwrapped.dynamics.fdm["fcs/elevator-cmd-norm"] = math.nan
    obs, reward, terminated, truncated, info = env.step(np.array([0.0], dtype=np.float32))
    assert terminated and not truncated
    assert (info["outcome"], info["failure"]) == ("failure", "nan")
    assert np.isfinite(obs).all() and math.isfinite(reward)
    obs, info = env.reset(seed=2)  # and the env is usable again
    assert np.isfinite(obs).all()
    assert env.step(np.array([0.0], dtype=np.float32))[2] is False


def test_an_extreme_bank_ends_the_episode_with_attitude():
    env = gym.make(JSBSIM_ID, scenario="paper")
    env.reset(seed=2)
    fdm = env.unwrapped.dynamics.fdm
    fdm["flightuq/ap/bank-limit-rad"] = math.radians(89.0)
    fdm["flightuq/gain/heading-to-bank"] = 30.0
    obs, _, terminated, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert terminated
    assert (info["outcome"], info["failure"]) == ("failure", "attitude")
    assert np.isfinite(obs).all()


def test_an_episode_writes_nothing_into_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make(JSBSIM_ID, scenario="paper-737")
    for seed in (1, 2):
        rollout(env, seed=seed)
    env.close()
    assert os.listdir(tmp_path) == []


def test_async_vector_env_with_two_workers_matches_single_envs():
    actions = ACTIONS[:3]
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make(JSBSIM_ID, scenario="paper")] * 2)
    try:
        obs, _ = vec.reset(seed=[11, 12])
        rewards = []
        for a in actions:
            obs, reward, *_ = vec.step(np.stack([a, -a]))
            rewards.append(reward)
    finally:
        vec.close()
    singles = [
        rollout(gym.make(JSBSIM_ID, scenario="paper"), s, acts) for s, acts in ((11, actions), (12, -actions))
    ]
    for i, single in enumerate(singles):
        np.testing.assert_array_equal(obs[i], single[-1][0])
        assert [r[i] for r in rewards] == [step[1] for step in single[1:]]
    assert not np.array_equal(obs[0], obs[1])


def test_jsbsim_env_is_a_heading_env_over_jsbsim_dynamics():
    from flightuq.dynamics.jsbsim_fdm import JSBSimDynamics

    env = gym.make(JSBSIM_ID, scenario="paper-737").unwrapped
    assert isinstance(env, HeadingEnv)
    assert isinstance(env.dynamics, JSBSimDynamics)
    assert env.dynamics.scenario.aircraft.model == "737"
