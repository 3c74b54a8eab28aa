"""Gymnasium registrations of the flightuq environments."""

from __future__ import annotations

import gymnasium as gym

KINEMATIC_ID = "flightuq/HeadingKinematic-v0"
JSBSIM_ID = "flightuq/HeadingJSBSim-v0"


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
