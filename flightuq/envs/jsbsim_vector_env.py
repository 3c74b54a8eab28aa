"""`JSBSimVectorEnv`: M JSBSim aircraft of `flightuq/HeadingJSBSim-v0` flown by W workers, a native
`gymnasium.vector.VectorEnv`.

Reached with `gymnasium.make_vec("flightuq/HeadingJSBSim-v0", num_envs=M,
vectorization_mode="vector_entry_point", scenario=..., workers=W)` or `flightuq.registration.make_vector_env`.

## Workers
The M aircraft are split into W contiguous slices (`numpy.array_split` of 0 … M-1); each worker holds one
`JSBSimSlice` (`flightuq.envs.jsbsim_slice`: its aircraft's `HeadingJSBSimEnv`s, stepped one after another,
with next-step autoreset), the same code whatever runs it (`flightuq.envs.workers`):
- `workers_on="local"` (default): W daemon processes on this machine, commands and results through pipes.
  Start method `start_method`: "fork" (the cheapest start-up: nothing is imported again; the workers use
  neither torch nor Ray, so those libraries' native threads in the parent are harmless) unless this process
  runs other Python threads or has joined Ray, then "forkserver": a fork can copy a lock another thread
  holds (Python's logging and I/O locks, gRPC's) and deadlock the worker on it. With "forkserver" or
  "spawn", the main script must guard its code with `if __name__ == "__main__":`.
- `workers_on="ray"`: W Ray actors of 1 CPU each, on the Ray cluster at `address` ("host:port",
  "ray://host:port", "auto"), or on a local Ray started with W CPUs when `address` is None; a Ray this process
  already joined is used as it is. Ray is imported only then.
- `workers_on="inline"`: the slices in this process, stepped at `step_wait` (debugging, reference timings).
`workers` defaults to the cores this process may use (`default_workers`) capped at M. A worker that raises or dies is
one `flightuq.envs.workers.WorkerError` line; `close()` ends the workers (a parent that dies leaves none).

Why not `gymnasium.vector.AsyncVectorEnv`: it runs one process per aircraft, so M aircraft need M processes
(M FDMs either way, but M > W processes compete for W cores), and its info batching is Gymnasium's (not the
kinematic vector env's masks, which the trainer reads). `tools/bench_jsbsim_vector.py` measured both on
this project's 2-core machine (idle): M = 2, W = 2 collects 99 decisions/s against AsyncVectorEnv's 105
(2 processes either way, within the machine's noise), M = 4, W = 2 collects 107 against its 4 processes'
94; so the slices.

## Stepping
`step_async(actions)` sends every worker its aircraft's actions and returns at once (a learner can run
gradient steps while the workers fly), `step_wait()` collects; `step(actions)` does both. Autoreset is
next-step (`AutoresetMode.NEXT_STEP`): the step after an aircraft's episode ended resets it, returns its first
observation with reward 0, terminated and truncated False, and ignores its action. `reset(seed=s)` seeds
sub-env i with s + i (or `seed=[s_0, …]`), as `KinematicVectorEnv` does, so the trajectories equal M single
`HeadingJSBSimEnv`s seeded so, bit for bit, whatever W and the transport. `reset(options=…)` passes the
single env's start options to every aircraft.

## Info
Exactly as `KinematicVectorEnv` builds it: arrays over aircraft, each key with its `_key` mask (`p_d`,
`nearest_detector_m`, `detected`, `success`, `decision`, `sim_time_s`, `lat_deg`, `lon_deg`, `heading_deg`,
`bank_deg`, `altitude_m`, `airspeed_mps`, `wind_north_mps`, `wind_east_mps`, `track_deg`, `drift_deg`,
`turbulence_level`); `reward_terms`, a dict of arrays by term with its masks inside; after a step `outcome`
(names, masked to the aircraft whose episode ended) and, on a step where an aircraft failed, `failure` (the
reason, masked to those). The values are the single envs'.

## Timing and state
`timings` holds each worker's `SliceTiming` of the last call (seconds in its FDMs, seconds in its slice).
`get_state()` returns None: a JSBSim FDM in flight cannot be saved exactly, so a resumed run restarts its
episodes. It does not render: `render_mode` must be None.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import sys
import threading
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.error import AlreadyPendingCallError, NoAsyncCallError
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from flightuq.cores import usable_cores
from flightuq.dynamics.jsbsim_overlay import check_model
from flightuq.envs.actions import batch_actions
from flightuq.envs.jsbsim_slice import SliceStep, SliceTiming, merge_info
from flightuq.envs.vector_env import sub_env_seeds
from flightuq.envs.workers import InlineWorkers, ProcessWorkers, RayWorkers
from flightuq.errors import ConfigError
from flightuq.scenario import DEFAULT_SCENARIO, Scenario, load_scenario
from flightuq.task.observation import observation_space

WORKERS_ON = ("local", "ray", "inline")


def default_start_method() -> str:
    """ "fork" unless this process runs other Python threads or has joined Ray (module docstring); then
    "forkserver" ("spawn" where neither exists)."""
    methods = mp.get_all_start_methods()
    ray = sys.modules.get("ray")
    threaded = threading.active_count() > 1 or (ray is not None and ray.is_initialized())
    if "fork" in methods and not threaded:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def default_workers(num_envs: int) -> int:
    """The cores this process may use (its CPU affinity, e.g. inside a container or a Ray task), at most one a
    aircraft: the worker count when none is given."""
    return max(1, min(usable_cores(), num_envs))


class JSBSimVectorEnv(VectorEnv):
    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int,
        scenario: str | Scenario = DEFAULT_SCENARIO,
        workers: int | None = None,
        workers_on: str = "local",
        address: str | None = None,
        start_method: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.closed = True  # until the workers are up: close() has nothing to end
        self.scenario = load_scenario(scenario)
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ConfigError(f"num_envs {num_envs!r}: the number of aircraft; allowed: an integer >= 1")
        if workers is None:
            workers = default_workers(num_envs)
        if not isinstance(workers, int) or isinstance(workers, bool) or not 1 <= workers <= num_envs:
            raise ConfigError(
                f"workers {workers!r}: allowed an integer from 1 to num_envs ({num_envs}); "
                "default the cores this process may use, capped at num_envs"
            )
        if workers_on not in WORKERS_ON:
            raise ConfigError(f"workers_on {workers_on!r}: allowed: {', '.join(WORKERS_ON)}")
        if address is not None and workers_on != "ray":
            raise ConfigError(f"address {address!r}: a Ray cluster's; allowed only with workers_on 'ray'")
        methods = mp.get_all_start_methods()
        if start_method is not None and (workers_on != "local" or start_method not in methods):
            raise ConfigError(
                f"start_method {start_method!r}: allowed with workers_on 'local': {', '.join(methods)}"
            )
        if render_mode is not None:
            raise ConfigError(
                f"render_mode {render_mode!r}: the vector env does not render; allowed: None "
                "(render a single env: gymnasium.make(id, render_mode=...))"
            )
        check_model(self.scenario.aircraft.model)  # an unsupported aircraft fails here, not in W workers
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self.scenario)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        parts = np.array_split(np.arange(num_envs), workers)
        self.slices = [(int(p[0]), len(p)) for p in parts]
        self.workers_on = workers_on
        self.start_method = (start_method or default_start_method()) if workers_on == "local" else None
        if workers_on == "local":
            assert self.start_method is not None
            self.workers: Any = ProcessWorkers(self.scenario, self.slices, self.start_method)
        elif workers_on == "ray":
            self.workers = RayWorkers(self.scenario, self.slices, address)
        else:
            self.workers = InlineWorkers(self.scenario, self.slices)
        self.closed = False
        self.timings: list[SliceTiming] = []
        self._pending = False
        self._reset_done = False

    @property
    def num_workers(self) -> int:
        return len(self.slices)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if self._pending:
            raise AlreadyPendingCallError("reset() while a step is in flight: step_wait() first", "step")
        seeds = sub_env_seeds(seed, self.num_envs)
        self.workers.call("reset", [(seeds[f : f + n], options) for f, n in self.slices])
        results: list[SliceStep] = self.workers.gather()
        self._reset_done = True
        self.timings = [r.timing for r in results]
        return np.concatenate([r.observation for r in results]), merge_info(
            [r.info for r in results], stepped=False
        )

    def step_async(self, actions: np.ndarray) -> None:
        """Send every worker its aircraft's actions; returns at once."""
        if self._pending:
            raise AlreadyPendingCallError("step_async() while a step is in flight: step_wait() first", "step")
        assert self._reset_done, "reset() first"
        a = batch_actions(actions, self.num_envs).astype(np.float32).reshape(self.num_envs, 1)
        self.workers.call("step", [(a[f : f + n],) for f, n in self.slices])
        self._pending = True

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Wait for the step `step_async` started; the transition as `step` returns it."""
        if not self._pending:
            raise NoAsyncCallError("step_wait() without step_async()", "step")
        self._pending = False
        results: list[SliceStep] = self.workers.gather()
        self.timings = [r.timing for r in results]
        return (
            np.concatenate([r.observation for r in results]),
            np.concatenate([r.reward for r in results]),
            np.concatenate([r.terminated for r in results]),
            np.concatenate([r.truncated for r in results]),
            merge_info([r.info for r in results], stepped=True),
        )

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self.step_async(actions)
        return self.step_wait()

    def get_state(self) -> None:
        """None: a JSBSim FDM in flight cannot be saved exactly (a resumed run restarts its episodes)."""
        return None

    def set_state(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> bool:
        """False: there is never a state to put back (`get_state` gives None)."""
        return False

    def close_extras(self, **kwargs: Any) -> None:
        self._pending = False
        self.workers.close()

    def __del__(self) -> None:
        if not getattr(self, "closed", True):
            # At interpreter shutdown this may fail: the daemon workers end with the interpreter anyway.
            with contextlib.suppress(Exception):
                self.close()
