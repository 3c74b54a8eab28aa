"""Gymnasium registrations of the flightuq environments, their ids, and building vector envs of them."""

from __future__ import annotations

import gymnasium as gym

from flightuq.errors import ConfigError

KINEMATIC_ID = "flightuq/HeadingKinematic-v0"
JSBSIM_ID = "flightuq/HeadingJSBSim-v0"
BACKENDS = {"kinematic": KINEMATIC_ID, "jsbsim": JSBSIM_ID}  # the CLI's --backend names


def register_envs() -> None:
    if KINEMATIC_ID not in gym.registry:
        gym.register(
            id=KINEMATIC_ID,
            entry_point="flightuq.envs.heading_env:HeadingKinematicEnv",
            vector_entry_point="flightuq.envs.vector_env:KinematicVectorEnv",
            disable_env_checker=False,
        )
    if JSBSIM_ID not in gym.registry:
        gym.register(id=JSBSIM_ID, entry_point="flightuq.envs.jsbsim_env:HeadingJSBSimEnv")


def make_vector_env(env_id: str, num_envs: int, scenario: object) -> gym.vector.VectorEnv:
    """flightuq ids use their native vector env (scenario passed through); any other Gymnasium id is wrapped
    in a SyncVectorEnv (next-step autoreset either way)."""
    register_envs()
    try:
        if env_id.startswith("flightuq/"):
            return gym.make_vec(
                env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", scenario=scenario
            )
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync")
    except gym.error.Error as e:
        raise ConfigError(f"--env {env_id}: cannot make this environment ({e})") from None
