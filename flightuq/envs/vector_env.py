"""`KinematicVectorEnv`: M aircraft stepped in one numpy call, a native `gymnasium.vector.VectorEnv`.

Reached with `gymnasium.make_vec("flightuq/HeadingKinematic-v0", num_envs=M,
vectorization_mode="vector_entry_point", scenario=...)`. Autoreset is next-step (gymnasium 1.x default): the
step after an aircraft's episode ends resets it, returns its first observation with reward 0, and ignores its
action. Sub-env i seeded with seed + i consumes exactly the random draws of `HeadingKinematicEnv` seeded so, so
with the same seeds and actions both produce the same trajectories.

Info holds arrays over aircraft (each key with its `_key` mask), the single env's keys as Gymnasium's own
vector envs would batch them: `p_d`, `nearest_detector_m`, `detected`, `success`, `decision`, `sim_time_s`,
`lat_deg`, `lon_deg`, `heading_deg`, `altitude_m`, `airspeed_mps`, `bank_deg`, the weather (`wind_north_mps`,
`wind_east_mps`, `track_deg`, `drift_deg`, `turbulence_level`); `reward_terms`, a dict of
arrays by term name (`heading`, `success_bonus`, `detection_penalty`, each with its mask inside, as
Gymnasium nests dicts) that add up in that order to the reward exactly (0 for an aircraft being reset);
`outcome` (names, masked to aircraft whose episode ended this step) and, on a step where an aircraft
failed (a turbulence upset), `failure` (the reason, masked to those). The values equal the single env's
for the same seeds and actions. It does not render: `render_mode` must be None (render a single env).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from flightuq.dynamics.kinematic import KinematicModel
from flightuq.dynamics.state import FLIGHT_FIELDS, WEATHER_FIELDS, AircraftState
from flightuq.envs.actions import batch_actions
from flightuq.envs.heading_env import RESET_DRAWS, start_values, weather_info
from flightuq.envs.uniforms import UniformStreams
from flightuq.errors import ConfigError
from flightuq.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from flightuq.task.observation import observation_space
from flightuq.task.task import OUTCOMES, RUNNING, Task

_OUTCOME_NAMES = np.array(OUTCOMES, dtype=object)


def sub_env_seeds(seed: int | list[int | None] | None, num_envs: int) -> list[int | None]:
    """Each sub-env's reset seed: seed + i for an int (as Gymnasium's own vector envs), a list as given."""
    if seed is None or isinstance(seed, int):
        return [None if seed is None else seed + i for i in range(num_envs)]
    if len(seed) != num_envs:
        raise ValueError(f"reset(seed=...) needs {num_envs} seeds, got {len(seed)}")
    return list(seed)


class KinematicVectorEnv(VectorEnv):
    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self, num_envs: int, scenario: str | Scenario = DEFAULT_SCENARIO, render_mode: str | None = None
    ) -> None:
        self.scenario = load_scenario(scenario)
        self.num_envs = num_envs
        self.task = Task(self.scenario)
        self.model = KinematicModel(self.scenario)
        self.weather = self.model.weather
        self.single_observation_space = observation_space(self.scenario)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        if render_mode is not None:
            raise ConfigError(
                f"render_mode {render_mode!r}: the native vector env does not render; allowed: None "
                "(render a single env: gymnasium.make(id, render_mode=...))"
            )
        self.render_mode = render_mode
        self._interval = self.scenario.timing.decision_interval_s
        self._all = np.arange(num_envs)
        self._streams: UniformStreams | None = None
        self._state: AircraftState | None = None
        self._decisions = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    @property
    def state(self) -> AircraftState:
        assert self._state is not None, "reset() first"
        return self._state

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = sub_env_seeds(seed, self.num_envs)
        if self._streams is None or any(s is not None for s in seeds):
            self._streams = UniformStreams([seeding.np_random(s)[0] for s in seeds])
        self._state = self._start(self._all)
        self._decisions[:] = 0
        self._autoreset[:] = False
        obs, p_d, nearest = self.task.start(self._state)
        return obs, self._info(p_d, nearest, None)

    def get_state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
        """Everything the next steps depend on (aircraft, decision counters, autoreset flags, the uniform
        streams) as (arrays, JSON-able metadata), so a checkpointed run resumes exactly; None before reset."""
        if self._streams is None or self._state is None:
            return None
        arrays = {f: np.array(getattr(self._state, f)) for f in self._state_fields()}
        arrays.update(decisions=self._decisions.copy(), autoreset=self._autoreset.copy())
        uniforms, generators = self._streams.get_state()
        arrays.update(uniforms)
        return arrays, {"failure": self._state.failure, "generators": generators}

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> bool:
        """Put back a state from `get_state`; False where it is for another number of aircraft."""
        if len(arrays.get("decisions", ())) != self.num_envs:
            return False
        self._state = AircraftState(*(np.array(arrays[f]) for f in FLIGHT_FIELDS), failure=meta["failure"])
        for f in self._state_fields()[len(FLIGHT_FIELDS) :]:
            if f in arrays:  # a state saved before the episode's cells were part of it has none
                setattr(self._state, f, np.array(arrays[f]))
        self._decisions[:] = arrays["decisions"]
        self._autoreset[:] = arrays["autoreset"]
        self._streams = UniformStreams.from_state(arrays, meta["generators"])
        return True

    def _state_fields(self) -> tuple[str, ...]:
        return FLIGHT_FIELDS if self.weather.still_air else (*FLIGHT_FIELDS, *WEATHER_FIELDS)

    def _start(self, idx: np.ndarray) -> AircraftState:
        assert self._streams is not None
        draws = self._streams.take(idx, RESET_DRAWS + self.weather.reset_draws)
        start = start_values(self.scenario, draws[:, :3])
        weather = draws[:, RESET_DRAWS:]
        wind = (
            None
            if self.weather.still_air
            else self.weather.episode_wind(weather[:, : self.weather.wind_draws])
        )
        cells = (
            self.weather.episode_cells(weather[:, self.weather.wind_draws :]) if self.weather.cells else None
        )
        return self.model.initial_state(start[:, 0], start[:, 1], start[:, 2], wind, cells)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        assert self._streams is not None and self._state is not None, "reset() first"
        change = self.task.heading_change_deg(batch_actions(actions, self.num_envs))
        # Each decision's draws: detection, then the turbulence's (as the single env takes them). Aircraft
        # being reset draw nothing: no detection (uniform 1) and a median, i.e. zero, disturbance.
        width = 1 + self.weather.decision_draws
        restarting = np.flatnonzero(self._autoreset)
        if restarting.size:
            active = np.flatnonzero(~self._autoreset)
            draws = np.full((self.num_envs, width), 0.5)
            draws[:, 0] = 1.0
            draws[active] = self._streams.take(active, width)
        else:
            draws = self._streams.take(self._all, width)
        state = self.model.propagate(self._state, change, draws[:, 1:] if width > 1 else None)
        self._decisions += 1
        uniforms = draws[:, 0]
        if restarting.size:
            state.put(restarting, self._start(restarting))
            self._decisions[restarting] = 0
        self._state = state
        result = self.task.evaluate(state, self._decisions, uniforms)
        if restarting.size:
            result.reward[restarting] = 0.0
            for value in result.reward_terms.values():
                value[restarting] = 0.0
            result.terminated[restarting] = False
            result.truncated[restarting] = False
            result.outcome[restarting] = RUNNING
            result.context.detected[restarting] = False
            result.context.success[restarting] = False
        self._autoreset = result.terminated | result.truncated
        ctx = result.context
        info = self._info(ctx.p_d, ctx.geometry.nearest_detector_m, result)
        return result.observation, result.reward, result.terminated, result.truncated, info

    def _info(self, p_d: np.ndarray, nearest: np.ndarray, result: Any) -> dict[str, Any]:
        s = self._state
        assert s is not None
        n = self.num_envs
        info: dict[str, Any] = {
            "p_d": p_d,
            "nearest_detector_m": nearest,
            "detected": np.zeros(n, bool) if result is None else result.context.detected,
            "success": np.zeros(n, bool) if result is None else result.context.success,
            "decision": self._decisions.copy(),
            "sim_time_s": self._decisions * self._interval,
            "lat_deg": s.lat_deg,
            "lon_deg": s.lon_deg,
            "heading_deg": s.heading_deg,
            "bank_deg": s.bank_deg,
            # Copies: the model hands these two on from step to step, and resets write into them.
            "altitude_m": s.altitude_m.copy(),
            "airspeed_mps": s.airspeed_mps.copy(),
        }
        info.update(weather_info(s, s.heading_deg))
        mask = np.ones(n, dtype=bool)
        for key in list(info):
            info["_" + key] = mask
        terms = {k: np.zeros(n) for k in self.task.zero_terms()} if result is None else result.reward_terms
        info["reward_terms"] = {**terms, **{"_" + k: mask for k in terms}}
        info["_reward_terms"] = mask
        if result is not None:
            ended = result.outcome != RUNNING
            info["outcome"] = np.where(ended, _OUTCOME_NAMES[result.outcome], None)
            info["_outcome"] = ended
            if s.failure is not None:  # a list over aircraft, only on a step where one upset
                failed = ended & np.array([f is not None for f in s.failure], dtype=bool)
                if failed.any():
                    info["failure"] = np.where(failed, np.array(s.failure, dtype=object), None)
                    info["_failure"] = failed
        return info
