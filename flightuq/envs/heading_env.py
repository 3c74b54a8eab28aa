"""Gymnasium env for the heading task over any dynamics backend (kinematic here, JSBSim in `jsbsim_env`).

## Description
An aircraft at constant altitude and airspeed must fly past a goal line (the paper: west past lon 0°) without
being detected. Each decision it commands a heading change; a backend flies it for one decision interval.
A scenario may add weather (`flightuq.dynamics.weather`): a steady wind the aircraft flies its heading
through (it drifts over the ground), drawn once per episode where it is a range, and turbulence everywhere or
in zones; in turbulence the aircraft may upset (a failure).

## Action space
`Box(-1, 1, (1,), float32)`: a heading change of a · `max_heading_change_deg` (20° in the paper). Values outside
[-1, 1] are clipped; an action of another shape or one that is NaN or infinite is a `ValueError`
(`flightuq.envs.actions`).

## Observation space
`Box((5 + 3·n_detectors,), float32)`: see `flightuq.task.observation` for the table (heading as sin/cos, goal
distance and bearing, each detector's distance and relative bearing; distances / `distance_scale_m`).

## Rewards
Sum of the scenario's terms: exp(-(h / heading_scale_deg)²) each decision, h = heading off the goal direction
(the heading flown, not the ground track: in a crosswind the best-rewarded heading drifts off the direct line);
plus `success_bonus` on crossing the goal line; minus `detection_penalty` on detection, or, with
`detection_penalty_charge = "expected"` (bundled paper, paper-737, gauntlet), minus p_d · `detection_penalty`
every decision.

## Starting state
Latitude, longitude and heading uniform in the scenario's `[start]` ranges (paper: lat 0°, lon 3°, heading
uniform in [-180°, 180°]). `reset(options={"lat_deg": …, "lon_deg": …, "heading_deg": …})` sets any of
them. A wind given as a [min, max] range is drawn uniformly with them (speed, then direction), from the same
generator.

## Episode end
Terminated on detection (sampled each decision from the env's own generator with p_d = 1 - Π(1 - p_j),
p_j = exp(-(d_j / range_j)²)), on crossing the goal line, or on a backend failure. Truncated at
`max_decisions`.

## Info
`p_d`, `nearest_detector_m`, `detected`, `success`, `decision`, the aircraft state (`lat_deg`, `lon_deg`,
`heading_deg`, `altitude_m`, `airspeed_mps`, `bank_deg`, `sim_time_s`), and `reward_terms`: the reward split
by term, `{"heading": …, "success_bonus": …, "detection_penalty": …}` (the `name`s of
`flightuq.task.rewards`; the penalty is ≤ 0), adding up in that order to the step's reward exactly, all 0.0
after `reset`. The weather: `wind_north_mps`, `wind_east_mps` (the episode's steady wind, as the vector
it blows towards; 0.0 in calm air), `track_deg` (ground track), `drift_deg` (track - heading) and
`turbulence_level` (the MIL-F-8785C level flown through in the decision, 0 = none). On the last step
`outcome` ("success" | "detected" | "truncated" | "failure") and, for a failure, `failure` (the reason).

## Rendering
`gym.make(id, render_mode=…, render_options={…})`; `metadata["render_fps"]` = 30 (one frame per decision).
- `"rgb_array"`: `render()` returns a top-down frame, (height, width, 3) uint8, north up: detectors with
  their 1x and 2x range rings, the goal line, the start, the track flown this episode and the aircraft with
  its heading (`flightuq.envs.render`: the projection, the fixed view and its clipping). Options `width`,
  `height` (pixels, default 400 x 400). Works with `gymnasium.wrappers.RecordVideo`; `"rgb_array_list"`
  through `gymnasium.make`'s own wrapper.
- `"rerun"`: every state (the start, then each decision's) streamed to a Rerun recording as the env steps,
  episode k of the env as the recording's episode k; `render()` returns None (`flightuq.envs.live`).
  Options `path` (an .rrd to write), `connect` (viewer URL), `spawn` (start a viewer; the default when
  neither `path` nor `connect` is given), `recording_id`, `controller` (the name the track is coloured by,
  default "policy"). The recording opens at the first step; `close()` completes it.
A mode ignores the other's options. An unknown mode or option, or a bad value, raises
`flightuq.errors.ConfigError` (see `flightuq.envs.render_modes`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.dynamics.kinematic import KinematicDynamics
from flightuq.dynamics.state import FLIGHT_FIELDS, AircraftState, Dynamics
from flightuq.dynamics.weather import Weather
from flightuq.envs.actions import single_action
from flightuq.envs.render_modes import RENDER_FPS, RENDER_MODES, open_view
from flightuq.envs.uniforms import UniformStream
from flightuq.errors import ConfigError
from flightuq.geodesy import wrap_deg
from flightuq.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from flightuq.task.observation import observation_space
from flightuq.task.task import OUTCOMES, RUNNING, Task, TaskStep

START_KEYS = ("lat_deg", "lon_deg", "heading_deg")
RESET_DRAWS = 4  # lat, lon, heading, and the backend's own seed (JSBSim's random seed); then the wind's


def backend_seed(uniform: float) -> int:
    return int(uniform * (2**31 - 1))


def start_values(scenario: Scenario, uniforms: np.ndarray) -> np.ndarray:
    """Map U[0,1) draws of shape (n, 3) onto the scenario's start ranges: columns lat, lon, heading. For a
    ring start the first two draws are the radius (uniform over the ring's area) and the bearing."""
    lo = np.array([getattr(scenario.start, k)[0] for k in START_KEYS])
    hi = np.array([getattr(scenario.start, k)[1] for k in START_KEYS])
    values = lo + (hi - lo) * uniforms
    if scenario.start.ring:
        from flightuq.geodesy import forward

        r0, r1 = scenario.start.radius_m
        radius = np.sqrt(r0**2 + (r1**2 - r0**2) * uniforms[:, 0])
        bearing = 360.0 * uniforms[:, 1] - 180.0
        n = len(values)
        values[:, 0], values[:, 1], _ = forward(np.full(n, lo[0]), np.full(n, lo[1]), bearing, radius)
    return values


class HeadingEnv(gym.Env[np.ndarray, np.ndarray]):
    """The heading task over any `Dynamics` backend; the module docstring above is its specification."""

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}  # noqa: RUF012

    def __init__(
        self,
        scenario: str | Scenario = DEFAULT_SCENARIO,
        dynamics: Dynamics | None = None,
        render_mode: str | None = None,
        render_options: dict[str, Any] | None = None,
    ) -> None:
        self.scenario = load_scenario(scenario)
        self._view = open_view(render_mode, render_options, self.scenario)  # first: a bad option fails fast
        self.task = Task(self.scenario)
        self.weather = Weather(self.scenario)
        self.dynamics = dynamics if dynamics is not None else self.make_dynamics(self.scenario)
        self.observation_space = observation_space(self.scenario)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.render_mode = render_mode
        self._stream: UniformStream | None = None
        self._state: AircraftState | None = None
        self._decisions = 0
        self._interval = self.scenario.timing.decision_interval_s

    @staticmethod
    def make_dynamics(scenario: Scenario) -> Dynamics:
        """The backend flown when none is given: the kinematic model here, another in a subclass."""
        return KinematicDynamics(scenario)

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
        draws = self._stream.take(RESET_DRAWS + self.weather.reset_draws)
        start = start_values(self.scenario, np.array([draws[:3]]))[0].tolist()
        if options and (unknown := set(options) - set(START_KEYS)):
            raise ConfigError(f"reset options {sorted(unknown)}: unknown; allowed: {', '.join(START_KEYS)}")
        for i, key in enumerate(START_KEYS):
            if options and key in options:
                start[i] = float(options[key])
        weather = {}  # still air passes no wind: a backend written before weather keeps working
        if not self.weather.still_air:
            drawn = np.array([draws[RESET_DRAWS:]])
            north, east = self.weather.episode_wind(drawn[:, : self.weather.wind_draws])
            weather["wind"] = (float(north[0]), float(east[0]))
            if self.weather.cells:
                weather["cells"] = self.weather.episode_cells(drawn[:, self.weather.wind_draws :])
        self._state = self.dynamics.reset(*start, seed=backend_seed(draws[3]), **weather)
        self._decisions = 0
        obs, p_d, nearest = self.task.start(self._state)
        info = self._info(p_d, nearest, None)
        if self._view is not None:
            self._view.reset(info)
        return self._single(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        assert self._stream is not None, "reset() first"
        change = self.task.heading_change_deg(single_action(action))
        if extra := self.weather.decision_draws:
            # Drawn whatever the backend, so both see the same detection draws for the same seed.
            draws = self._stream.take(1 + extra)
            self._state = self.dynamics.step(change, draws[1:])
        else:
            self._state = self.dynamics.step(change)
            draws = self._stream.take(1)
        self._decisions += 1
        result = self.task.evaluate(self._state, self._decisions, draws[0])
        ctx = result.context
        reward = _first(result.reward)
        info = self._info(ctx.p_d, ctx.geometry.nearest_detector_m, result)
        if self._view is not None:
            self._view.step(info, reward)
        return (
            self._single(result.observation),
            reward,
            bool(_first(result.terminated)),
            bool(_first(result.truncated)),
            info,
        )

    def render(self) -> np.ndarray | None:
        """The frame of the current state in "rgb_array" mode; None otherwise (see Rendering above)."""
        return None if self._view is None else self._view.render()

    def close(self) -> None:
        """Completes a "rerun" recording; safe to call twice."""
        if self._view is not None:
            self._view.close()
        super().close()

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
            "reward_terms": self.task.zero_terms() if result is None else _floats(result),
        }
        for name in FLIGHT_FIELDS:
            info[name] = s.scalar(name)
        info.update(weather_info(s, info["heading_deg"]))
        if result is not None and (outcome := int(_first(result.outcome))) != RUNNING:
            info["outcome"] = OUTCOMES[outcome]
            if s.failure is not None and s.failure[0] is not None:
                info["failure"] = s.failure[0]
        return info


def weather_info(state: AircraftState, heading_deg: Any) -> dict[str, Any]:
    """Wind (the vector it blows towards, m/s), ground track, drift (track - heading) and turbulence level
    of one aircraft (floats, the level an int), or of a vector env's (arrays): calm where the state has none."""
    many = isinstance(heading_deg, np.ndarray)

    def value(name: str, calm: Any) -> Any:
        v = getattr(state, name)
        if v is None:
            return np.full(heading_deg.shape, calm) if many else calm
        return np.array(v) if many else type(calm)(_first(v))

    track = value("track_deg", 0.0) if state.track_deg is not None else heading_deg
    return {
        "wind_north_mps": value("wind_north_mps", 0.0),
        "wind_east_mps": value("wind_east_mps", 0.0),
        "track_deg": track,
        "drift_deg": wrap_deg(track - heading_deg),
        "turbulence_level": value("turbulence_level", 0),
    }


def _first(x: Any) -> Any:
    """A value of the (only) aircraft: backends may hand back floats or 1-element arrays."""
    return x.item(0) if isinstance(x, np.ndarray) else x


def _floats(result: TaskStep) -> dict[str, float]:
    """The terms as floats: the task's own dict where they are already (the kinematic float path)."""
    if isinstance(result.reward, np.ndarray):  # so are the terms it adds up
        return {name: _first(value) for name, value in result.reward_terms.items()}
    return result.reward_terms


class HeadingKinematicEnv(HeadingEnv):
    """`flightuq/HeadingKinematic-v0`: the heading task on the fast kinematic model."""
