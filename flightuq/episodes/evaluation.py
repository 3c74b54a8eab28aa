"""Evaluation: fly N episodes with a fixed policy and summarise their outcomes and uncertainty.

On the kinematic backend (or any Gymnasium id) the N episodes fly side by side in the vector env
(`batched.fly_batch`); on JSBSim one after another in one env (`loop.fly_episode`), reset with the same seeds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.callables import Policy, Uncertainty
from flightuq.controllers.base import FunctionController
from flightuq.episodes.batched import fly_batch
from flightuq.episodes.episode import Episode
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import summarize
from flightuq.errors import ConfigError
from flightuq.registration import JSBSIM_ID, make_vector_env

MODES = ("vector", "jsbsim")  # all aircraft at once in the vector env, or one by one on JSBSim


def evaluation_episodes(
    policy: Policy,
    env_id: str,
    scenario: str,
    episodes: int,
    *,
    seed: int = 0,
    backend: str = "vector",
    uncertainty: Uncertainty | None = None,
    to_agent_action: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[Episode]:
    """`episodes` episodes of the deterministic `policy`, reset with seeds seed, seed + 1, ...

    backend "vector" flies them at once in `env_id`'s vector env; "jsbsim" one by one on
    flightuq/HeadingJSBSim-v0. With `uncertainty(obs, agent_action)` each decision's (u_e, u_a) is kept."""
    if backend not in MODES:
        raise ConfigError(f"backend {backend!r}: must be one of {', '.join(MODES)}")
    controller = FunctionController(policy, uncertainty=uncertainty, to_agent_action=to_agent_action)
    if backend == "jsbsim":
        env = gym.make(JSBSIM_ID, scenario=scenario)
        try:
            return [fly_episode(env, controller, index=i, seed=seed + i) for i in range(episodes)]
        finally:
            env.close()
    vector = make_vector_env(env_id, episodes, scenario)
    try:
        return fly_batch(
            vector, controller, seed=seed, uncertainty=uncertainty, to_agent_action=to_agent_action
        )
    finally:
        vector.close()


def evaluation_seed(train_seed: int) -> int:
    """The first start seed of a trained agent's evaluation: apart from the seeds its training reset with."""
    return 10_000 + train_seed


def evaluate_policy(
    policy: Policy, env_id: str, scenario: str, episodes: int, **kwargs: Any
) -> dict[str, Any]:
    """`summarize` of `evaluation_episodes` (same arguments), with the env flown and the wall time."""
    return evaluated_episodes(policy, env_id, scenario, episodes, **kwargs)[0]


def evaluated_episodes(
    policy: Policy, env_id: str, scenario: str, episodes: int, **kwargs: Any
) -> tuple[dict[str, Any], list[Episode]]:
    """`evaluate_policy`'s summary and the episodes it summarises (to record them without flying again)."""
    t0 = time.perf_counter()
    flown = evaluation_episodes(policy, env_id, scenario, episodes, **kwargs)
    env = JSBSIM_ID if kwargs.get("backend") == "jsbsim" else env_id
    return {"env": env, **summarize(flown), "wall_s": time.perf_counter() - t0}, flown
