"""Collecting experience: one vector-env step at a time into the replay buffer, with episode bookkeeping.

The collector's state (current observations, episodes in progress, the env's own state where it can be
saved) goes into every checkpoint, so a resumed run continues the very episodes the interrupted one was
flying. Reset steps of the next-step autoreset are not transitions: they are neither stored nor counted.

`collect(..., while_stepping=work)` overlaps `work` with the env's step: `step_async(actions)`, then `work`,
then `step_wait()` (an env whose workers step the FDMs in other processes, the JSBSim vector env). `wait_s`
adds up the time the caller was blocked on the env (all of `step` without overlap).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.spaces import to_env_action

Arrays = dict[str, np.ndarray]


class Collector:
    """Steps a vector env with a policy of the agent's [-1, 1] actions and stores the real transitions."""

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        act_low: np.ndarray,
        act_high: np.ndarray,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.env, self.act_low, self.act_high, self.clock = env, act_low, act_high, clock
        n = env.num_envs
        self.obs: np.ndarray | None = None
        self.autoreset = np.zeros(n, dtype=bool)  # this step resets these envs: no transition
        self.ep_return = np.zeros(n)
        self.recent: deque[tuple[float, float, float]] = deque(maxlen=100)  # (return, success, detected)
        self.step = 0  # transitions stored so far
        self.episodes = 0
        self.wait_s = 0.0  # time blocked on the env's step, by `clock`

    def reset(self, seed: int) -> None:
        """Fresh episodes in every env (episodes in progress are dropped)."""
        self.obs, _ = self.env.reset(seed=seed)
        self.autoreset[:] = False
        self.ep_return[:] = 0.0

    def collect(
        self,
        policy: Callable[[np.ndarray], np.ndarray],
        buffer: ReplayBuffer,
        while_stepping: Callable[[int, int], None] | None = None,
    ) -> int:
        """One env step for every env; returns the number of transitions stored. `while_stepping(n_new,
        step)`, given, runs between `step_async` and `step_wait` with the transitions this step will store and
        the step count after it; the buffer it sees does not hold them yet."""
        assert self.obs is not None, "reset() or load_state() first"
        action = policy(self.obs)
        env_action = to_env_action(action, self.act_low, self.act_high)
        if while_stepping is None:
            started = self.clock()
            next_obs, reward, terminated, truncated, info = self.env.step(env_action)
        else:
            self.env.step_async(env_action)
            n_new = int((~self.autoreset).sum())
            while_stepping(n_new, self.step + n_new)
            started = self.clock()
            next_obs, reward, terminated, truncated, info = self.env.step_wait()
        self.wait_s += self.clock() - started
        real = ~self.autoreset
        # `terminated` alone zeroes the bootstrap: a truncated episode's next state still has a value.
        buffer.add(self.obs[real], action[real], reward[real], next_obs[real], terminated[real])
        self.ep_return[real] += reward[real]
        for i in np.flatnonzero((terminated | truncated) & real):
            self.recent.append(
                (float(self.ep_return[i]), _flag(info, "success", i), _flag(info, "detected", i))
            )
            self.episodes += 1
            self.ep_return[i] = 0.0
        self.autoreset = terminated | truncated
        self.obs = next_obs
        n_new = int(real.sum())
        self.step += n_new
        return n_new

    def state(self) -> tuple[Arrays, dict[str, Any]]:
        """(arrays, JSON-able metadata) to continue exactly where this collector is."""
        assert self.obs is not None
        arrays = {"obs": self.obs, "autoreset": self.autoreset, "ep_return": self.ep_return}
        meta: dict[str, Any] = {
            "step": self.step,
            "episodes": self.episodes,
            "recent": [list(r) for r in self.recent],
        }
        env_state = env_snapshot(self.env)
        if env_state is not None:
            env_arrays, meta["env"] = env_state
            arrays.update({f"env.{k}": v for k, v in env_arrays.items()})
        return arrays, meta

    def load_state(self, arrays: Arrays, meta: dict[str, Any]) -> bool:
        """Restore `state()`. Returns False where the env's own state was not saved or cannot be restored
        into this env: then the counters are restored and the caller must `reset` the episodes."""
        self.step, self.episodes = meta["step"], meta["episodes"]
        self.recent.clear()
        self.recent.extend(tuple(r) for r in meta["recent"])
        env_arrays = {k[4:]: v for k, v in arrays.items() if k.startswith("env.")}
        if "env" not in meta or not env_restore(self.env, env_arrays, meta["env"]):
            return False
        self.obs = np.array(arrays["obs"])
        self.autoreset = np.array(arrays["autoreset"])
        self.ep_return = np.array(arrays["ep_return"])
        return True


def env_snapshot(env: gym.vector.VectorEnv) -> tuple[Arrays, dict[str, Any]] | None:
    """The env's state as (arrays, JSON-able metadata) from its `get_state()`, or None where it has none."""
    get_state = getattr(env.unwrapped, "get_state", None)
    return get_state() if get_state is not None else None


def env_restore(env: gym.vector.VectorEnv, arrays: Arrays, meta: dict[str, Any]) -> bool:
    """Put a state from `env_snapshot` back; False if this env cannot take it."""
    set_state = getattr(env.unwrapped, "set_state", None)
    return bool(set_state(arrays, meta)) if set_state is not None else False


def _flag(info: dict[str, Any], key: str, i: int) -> float:
    """info[key][i] as 1.0/0.0, NaN where the env does not report it."""
    if key not in info:
        return math.nan
    return float(bool(np.asarray(info[key])[i]))
