"""A stand-in for a vector env whose aircraft step in worker processes (the JSBSim vector env), for the
trainer's tests and `tools/bench_train_overlap.py` (not part of the package: only they use it): the kinematic vector env behind `step_async` /
`step_wait`, each step taking `step_time_s` of wall time from `step_async` (a worker busy elsewhere: the
caller is free meanwhile), and no state to save (`get_state()` is None, as for FDMs in flight)."""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.envs.vector_env import KinematicVectorEnv


class WorkerSteppedEnv(gym.vector.VectorEnv):
    def __init__(self, num_envs: int, scenario: Any = "paper", step_time_s: float = 0.0) -> None:
        self.inner = KinematicVectorEnv(num_envs, scenario)
        self.num_envs = num_envs
        self.single_observation_space = self.inner.single_observation_space
        self.single_action_space = self.inner.single_action_space
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space
        self.metadata = self.inner.metadata
        self.step_time_s = step_time_s
        self.steps = 0
        self.step_async_times: list[float] = []  # perf_counter at each step_async: the loop's period
        self._pending: tuple[Any, ...] | None = None
        self._ready_at = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, ...]:
        return self.inner.reset(seed=seed, options=options)

    def step_async(self, actions: np.ndarray) -> None:
        assert self._pending is None, "step_wait() first"
        now = time.perf_counter()
        self.step_async_times.append(now)
        self._ready_at = now + self.step_time_s
        self._pending = self.inner.step(actions)  # ~0.1 ms for 8 aircraft: the "send" of a real env

    def step_wait(self) -> tuple[Any, ...]:
        assert self._pending is not None, "step_async() first"
        result, self._pending = self._pending, None
        delay = self._ready_at - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        self.steps += 1
        return result

    def step(self, actions: np.ndarray) -> tuple[Any, ...]:
        self.step_async(actions)
        return self.step_wait()

    def get_state(self) -> None:
        return None  # an FDM's state in flight cannot be saved

    def close(self, **kwargs: Any) -> None:
        self.inner.close()
