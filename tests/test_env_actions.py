"""Every env of the heading task checks its action as a Gymnasium user expects: another shape or a NaN /
infinite value is a ValueError saying what is allowed, before anything steps; a finite value outside
[-1, 1] is clipped, as documented."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from flightuq.envs.jsbsim_vector_env import JSBSimVectorEnv
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID

M = 2


def single(env_id: str) -> gym.Env:
    env = gym.make(env_id, scenario="paper")
    env.reset(seed=3)
    return env


def vector(env_id: str) -> gym.vector.VectorEnv:
    if env_id == JSBSIM_ID:
        env = JSBSimVectorEnv(M, "paper", workers=1, workers_on="inline")
    else:
        env = gym.make_vec(env_id, num_envs=M, vectorization_mode="vector_entry_point", scenario="paper")
    env.reset(seed=3)
    return env


@pytest.mark.parametrize("env_id", [KINEMATIC_ID, JSBSIM_ID], ids=["kinematic", "jsbsim"])
def test_a_single_env_refuses_a_second_value_and_a_nan(env_id):
    env = single(env_id)
    try:
        before = env.unwrapped.state
        with pytest.raises(ValueError, match=r"action \[0\.1 0\.2\]: shape \(2,\); allowed: shape \(1,\)"):
            env.step(np.array([0.1, 0.2]))
        for bad in (np.nan, np.inf, -np.inf):
            with pytest.raises(
                ValueError, match=r"not finite; allowed: one finite heading command in \[-1, 1\]"
            ):
                env.step(np.array([bad], dtype=np.float32))
        assert env.unwrapped.state is before  # nothing stepped
        assert env.unwrapped._decisions == 0
    finally:
        env.close()


def test_a_single_env_clips_a_finite_action_outside_the_box():
    """Clipping stays: 5.0 turns as far as 1.0 does, from the same start."""
    headings = []
    for action in (5.0, 1.0):
        env = single(KINEMATIC_ID)
        env.step(np.array([action], dtype=np.float32))
        headings.append(env.unwrapped.state.heading_deg)
        env.close()
    assert headings[0] == headings[1]


@pytest.mark.parametrize("env_id", [KINEMATIC_ID, JSBSIM_ID], ids=["kinematic", "jsbsim"])
def test_a_vector_env_refuses_a_wrong_shape_and_a_nan(env_id):
    env = vector(env_id)
    try:
        with pytest.raises(ValueError, match=rf"actions: shape \({M}, 2\); allowed: \({M}, 1\) or \({M},\)"):
            env.step(np.zeros((M, 2), dtype=np.float32))
        with pytest.raises(ValueError, match=rf"actions: shape \({M + 1}, 1\)"):
            env.step(np.zeros((M + 1, 1), dtype=np.float32))
        actions = np.zeros((M, 1), dtype=np.float32)
        actions[1, 0] = np.nan
        with pytest.raises(ValueError, match=r"actions: not finite for aircraft 1 \(nan\)"):
            env.step(actions)
        # Refused before a step is in flight: the env still steps.
        obs, reward, *_ = env.step(np.zeros((M, 1), dtype=np.float32))
        assert obs.shape[0] == M and np.isfinite(reward).all()
    finally:
        env.close()
