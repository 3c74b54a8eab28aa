"""The agent's view of an env: its flat Box spaces, and mapping [-1, 1] actions onto them."""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from flightuq import registration
from flightuq.errors import ConfigError
from flightuq.registration import make_vector_env

if TYPE_CHECKING:
    from flightuq.agent.config import TrainConfig


def make_training_env(config: TrainConfig) -> gym.vector.VectorEnv:
    """The vector env a run trains on: JSBSim's with its W workers (local processes or Ray actors), any
    other id as `make_vector_env` builds it."""
    if config.backend != "jsbsim":
        return registration.make_vector_env(config.env_id, config.num_envs, config.scenario)
    params = inspect.signature(registration.make_vector_env).parameters
    if "workers" not in params and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise ConfigError(
            "--backend jsbsim: this flightuq has no JSBSim vector env yet (flightuq.registration.make_vector_env "
            "takes no workers)"
        )
    return registration.make_vector_env(
        config.env_id,
        config.num_envs,
        config.scenario,
        workers=config.env_workers,
        workers_on=config.env_workers_on,
        address=config.env_address,
    )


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


__all__ = ["check_spaces", "make_training_env", "make_vector_env", "to_agent_action", "to_env_action"]


def to_agent_action(action: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The inverse of `to_env_action`: the env's Box [low, high] onto the agent's [-1, 1]."""
    return (2.0 * (np.asarray(action, np.float32) - low) / (high - low) - 1.0).astype(np.float32)
