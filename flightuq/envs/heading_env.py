"""Gymnasium env for the heading task over any dynamics backend (kinematic here, JSBSim in `jsbsim_env`).

## Description
An aircraft at constant altitude and airspeed must fly past a goal line (the paper: west past lon 0°) without
being detected. Each decision it commands a heading change; a backend flies it for one decision interval.

## Action space
`Box(-1, 1, (1,), float32)`: a heading change of a · `max_heading_change_deg` (20° in the paper). Values outside
[-1, 1] are clipped.

## Observation space
`Box((5 + 3·n_detectors,), float32)`: see `flightuq.task.observation` for the table (heading as sin/cos, goal
distance and bearing, each detector's distance and relative bearing; distances / `distance_scale_m`).

## Rewards
Sum of the scenario's terms: exp(-(h / heading_scale_deg)²) each decision, h = heading off the goal direction;
plus `success_bonus` on crossing the goal line; minus `detection_penalty` on detection, or, with
`detection_penalty_charge = "expected"` (bundled paper, paper-737, gauntlet), minus p_d · `detection_penalty`
every decision.

## Starting state
Latitude, longitude and heading uniform in the scenario's `[start]` ranges (paper: lat 0°, lon 3°, heading
uniform in [-180°, 180°]). `reset(options={"lat_deg": …, "lon_deg": …, "heading_deg": …})` sets any of them.

## Episode end
Terminated on detection (sampled each decision from the env's own generator with p_d = 1 - Π(1 - p_j),
p_j = exp(-(d_j / range_j)²)), on crossing the goal line, or on a backend failure. Truncated at
`max_decisions`.

## Info
`p_d`, `nearest_detector_m`, `detected`, `success`, `decision`, the aircraft state (`lat_deg`, `lon_deg`,
`heading_deg`, `altitude_m`, `airspeed_mps`, `bank_deg`, `sim_time_s`); on the last step `outcome`
("success" | "detected" | "truncated" | "failure") and, for a failure, `failure` (the reason).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.dynamics.kinematic import KinematicDynamics
from flightuq.dynamics.state import AircraftState, Dynamics
from flightuq.envs.uniforms import UniformStream
from flightuq.errors import ConfigError
from flightuq.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from flightuq.task.observation import observation_space
from flightuq.task.task import OUTCOMES, RUNNING, Task, TaskStep

START_KEYS = ("lat_deg", "lon_deg", "heading_deg")
STATE_KEYS = ("lat_deg", "lon_deg", "heading_deg", "altitude_m", "airspeed_mps", "bank_deg")
RESET_DRAWS = 4  # lat, lon, heading, and the backend's own seed (JSBSim's random seed)


def backend_seed(uniform: float) -> int:
    return int(uniform * (2**31 - 1))


def start_values(scenario: Scenario, uniforms: np.ndarray) -> np.ndarray:
    """Map U[0,1) draws of shape (n, 3) onto the scenario's start ranges: columns lat, lon, heading."""
    lo = np.array([getattr(scenario.start, k)[0] for k in START_KEYS])
    hi = np.array([getattr(scenario.start, k)[1] for k in START_KEYS])
    return lo + (hi - lo) * uniforms


class HeadingEnv(gym.Env[np.ndarray, np.ndarray]):
    """The heading task over any `Dynamics` backend; the module docstring above is its specification."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium convention)

    def __init__(
        self,
        scenario: str | Scenario = DEFAULT_SCENARIO,
        dynamics: Dynamics | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.scenario = load_scenario(scenario)
        self.task = Task(self.scenario)
        self.dynamics = dynamics if dynamics is not None else KinematicDynamics(self.scenario)
        self.observation_space = observation_space(self.scenario)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.render_mode = render_mode
        self._stream: UniformStream | None = None
        self._state: AircraftState | None = None
        self._decisions = 0
        self._interval = self.scenario.timing.decision_interval_s

    @property
    def state(self) -> AircraftState:
        """The aircraft's current state."""
        assert self._state is not None, "reset() first"
        return self._state

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if self._stream is None or seed is not None:
            self._stream = UniformStream(self.np_random)
        draws = self._stream.take(RESET_DRAWS)
        start = start_values(self.scenario, np.array([draws[:3]]))[0].tolist()
        if options and (unknown := set(options) - set(START_KEYS)):
            raise ConfigError(f"reset options {sorted(unknown)}: unknown; allowed: {', '.join(START_KEYS)}")
        for i, key in enumerate(START_KEYS):
            if options and key in options:
                start[i] = float(options[key])
        self._state = self.dynamics.reset(*start, seed=backend_seed(draws[3]))
        self._decisions = 0
        obs, p_d, nearest = self.task.start(self._state)
        return self._single(obs), self._info(p_d, nearest, None)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        assert self._stream is not None, "reset() first"
        change = self.task.heading_change_deg(np.asarray(action).flat[0])
        self._state = self.dynamics.step(change)
        self._decisions += 1
        result = self.task.evaluate(self._state, self._decisions, self._stream.take(1)[0])
        ctx = result.context
        return (
            self._single(result.observation),
            _first(result.reward),
            bool(_first(result.terminated)),
            bool(_first(result.truncated)),
            self._info(ctx.p_d, ctx.geometry.nearest_detector_m, result),
        )

    @staticmethod
    def _single(obs: np.ndarray) -> np.ndarray:
        return obs[0] if obs.ndim == 2 else obs

    def _info(self, p_d: Any, nearest: Any, result: TaskStep | None) -> dict[str, Any]:
        s = self._state
        assert s is not None
        info: dict[str, Any] = {
            "p_d": _first(p_d),
            "nearest_detector_m": _first(nearest),
            "detected": result is not None and bool(_first(result.context.detected)),
            "success": result is not None and bool(_first(result.context.success)),
            "decision": self._decisions,
            "sim_time_s": self._decisions * self._interval,
        }
        for name in STATE_KEYS:
            info[name] = s.scalar(name)
        if result is not None and (outcome := int(_first(result.outcome))) != RUNNING:
            info["outcome"] = OUTCOMES[outcome]
            if s.failure is not None and s.failure[0] is not None:
                info["failure"] = s.failure[0]
        return info


def _first(x: Any) -> Any:
    """A value of the (only) aircraft: backends may hand back floats or 1-element arrays."""
    return x.item(0) if isinstance(x, np.ndarray) else x


class HeadingKinematicEnv(HeadingEnv):
    """`flightuq/HeadingKinematic-v0`: the heading task on the fast kinematic model."""

    def __init__(self, scenario: str | Scenario = DEFAULT_SCENARIO, render_mode: str | None = None) -> None:
        super().__init__(scenario, None, render_mode)
