"""Building the environments the agent trains and evaluates on."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from flightuq.errors import ConfigError

KINEMATIC_ID = "flightuq/HeadingKinematic-v0"
JSBSIM_ID = "flightuq/HeadingJSBSim-v0"


def make_vector_env(env_id: str, num_envs: int, scenario: str) -> gym.vector.VectorEnv:
    """flightuq ids use their native vector env (scenario passed through); any other Gymnasium id is wrapped
    in a SyncVectorEnv (next-step autoreset either way)."""
    import flightuq  # noqa: F401  (registers the flightuq ids)

    try:
        if env_id.startswith("flightuq/"):
            return gym.make_vec(
                env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", scenario=scenario
            )
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync")
    except gym.error.Error as e:
        raise ConfigError(f"--env {env_id}: cannot make this environment ({e})") from None


def check_spaces(env: gym.vector.VectorEnv) -> tuple[int, int, np.ndarray, np.ndarray]:
    """obs_dim, act_dim and the action bounds of a vector env with flat Box spaces."""
    obs_space, act_space = env.single_observation_space, env.single_action_space
    if not isinstance(obs_space, gym.spaces.Box) or len(obs_space.shape) != 1:
        raise ConfigError(f"environment observation space must be a flat Box, got {obs_space}")
    if not isinstance(act_space, gym.spaces.Box) or len(act_space.shape) != 1:
        raise ConfigError(f"environment action space must be a flat Box, got {act_space}")
    return (
        obs_space.shape[0],
        act_space.shape[0],
        act_space.low.astype(np.float32),
        act_space.high.astype(np.float32),
    )


def to_env_action(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Map the agent's [-1, 1] actions onto the env's Box [low, high]."""
    return (low + 0.5 * (action + 1.0) * (high - low)).astype(np.float32)
