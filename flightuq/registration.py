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
        gym.register(
            id=JSBSIM_ID,
            entry_point="flightuq.envs.jsbsim_env:HeadingJSBSimEnv",
            vector_entry_point="flightuq.envs.jsbsim_vector_env:JSBSimVectorEnv",
        )


def make_vector_env(env_id: str, num_envs: int, scenario: object, **kwargs: object) -> gym.vector.VectorEnv:
    """flightuq ids use their native vector env (scenario passed through); any other Gymnasium id is wrapped
    in a SyncVectorEnv (next-step autoreset either way).

    `kwargs` are backend options, passed to the JSBSim vector env (`flightuq.envs.jsbsim_vector_env`):
    `workers`, `workers_on` ("local" | "ray" | "inline"), `address` (a Ray cluster's), `start_method`.
    One given as None is left at its default; one given for an env that steps in this process is a
    `ConfigError`."""
    register_envs()
    options = {k: v for k, v in kwargs.items() if v is not None}
    if options and env_id != JSBSIM_ID:
        name = next(iter(options))
        raise ConfigError(f"{name}: {env_id} steps in this process; worker options are for {JSBSIM_ID} only")
    try:
        if env_id.startswith("flightuq/"):
            return gym.make_vec(
                env_id,
                num_envs=num_envs,
                vectorization_mode="vector_entry_point",
                scenario=scenario,
                **options,
            )
        return gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync")
    except gym.error.Error as e:
        raise ConfigError(f"--env {env_id}: cannot make this environment ({e})") from None
