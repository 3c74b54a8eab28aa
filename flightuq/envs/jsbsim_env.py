"""`flightuq/HeadingJSBSim-v0`: the heading task of `HeadingEnv` on JSBSim flight dynamics.

Observation, action, reward, detection, termination, `info` (with `reward_terms`) and the render modes
("rgb_array", "rerun", with the same options) are the shared task's (see `flightuq.envs.heading_env`); only
the dynamics differ: a stock JSBSim aircraft (the scenario's `aircraft.model`) flown by flightuq's autopilot,
which turns to current heading + a·max_heading_change_deg and holds the scenario's altitude and airspeed. A backend failure (non-finite state, extreme attitude,
altitude loss, overload) terminates the episode with `info["outcome"] == "failure"` and `info["failure"]`
naming the reason. One JSBSim FDM per env, reused across resets; under `AsyncVectorEnv` each worker
process builds its own.

Weather (docs/weather.md): the episode's steady wind is in the trim, so the aircraft flies its heading at the
scenario's true airspeed through the moving air from the first frame; turbulence is JSBSim's own MIL-F-8785C
Dryden model at the level of the aircraft's position (background and zones, updated once per simulated
second), seeded per episode, so the same seed flies the same turbulence. The kinematic model's turbulence
draws the env takes every decision are ignored here. Severe turbulence (level 6 and up) upsets the c172p's
autopilot within a few decisions: the episode ends with `info["failure"] == "attitude"`.
"""

from __future__ import annotations

from flightuq.dynamics.jsbsim_fdm import JSBSimDynamics
from flightuq.dynamics.state import Dynamics
from flightuq.envs.heading_env import HeadingEnv
from flightuq.scenario import Scenario


class HeadingJSBSimEnv(HeadingEnv):
    """The heading task on `JSBSimDynamics` (n = 1)."""

    @staticmethod
    def make_dynamics(scenario: Scenario) -> Dynamics:
        return JSBSimDynamics(scenario)
