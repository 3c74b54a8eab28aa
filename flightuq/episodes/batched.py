"""The batched episode loop: many episodes side by side in one vector env, one per sub-env.

Sub-env i is reset with seed + i, so episode i here is the single-env loop's episode seeded so (the native
kinematic vector env consumes the same draws). Only each sub-env's first episode counts: with next-step
autoreset a finished sub-env restarts, and its later steps are ignored. Any Gymnasium id works; values an
env does not report in `info` are NaN.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from flightuq.callables import Uncertainty
from flightuq.controllers.base import Controller
from flightuq.envs.info_keys import STATE_INFO_KEYS, WEATHER_INFO_KEYS
from flightuq.episodes.episode import Episode, SwitchEvent
from flightuq.episodes.loop import weather_value


def fly_batch(
    env: Any,
    controller: Controller,
    *,
    seed: int = 0,
    uncertainty: Uncertainty | None = None,
    to_agent_action: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[Episode]:
    """One episode per sub-env of the vector env `env` (closed by the caller).

    With `uncertainty(obs, agent_action)`, every decision's (u_e, u_a) at the action taken is kept (the
    final state's is NaN); `to_agent_action` maps env actions to the critics' action space first."""
    if not getattr(controller, "batchable", False):
        raise ValueError(f"controller {controller.name!r} keeps per-episode state; fly it with fly_episode")
    controller.reset(seed)
    obs, info = env.reset(seed=seed)
    record = BatchRecord(env.num_envs, info, seed)
    while record.running.any():
        action = np.asarray(controller.act(obs), dtype=np.float32).reshape(record.n, -1)
        if uncertainty is not None:
            agent_action = action if to_agent_action is None else to_agent_action(action)
            u = np.full((2, record.n), np.nan)
            u[:, record.running] = uncertainty(obs[record.running], agent_action[record.running])
            record.decision(u_e=u[0], u_a=u[1])
        obs, reward, terminated, truncated, info = env.step(action)
        record.step(action, reward, terminated, truncated, info)
    return record.episodes(controller.decided_by())


class BatchRecord:
    """What a batched loop keeps of each sub-env's first episode, and the `Episode`s it makes of it.

    Per decision: `decision(**series)` (optional: per-decision values such as u_e, NaN where a sub-env no
    longer runs; the final state gets NaN), then `step(...)` with the env's transition. `running` says which
    sub-envs are still in their first episode."""

    def __init__(self, n: int, info: dict[str, Any], seed: int) -> None:
        self.n, self.seed = n, seed
        self.t0 = time.perf_counter()
        self.rows = [_state_rows(info, n)]
        self.rewards: list[np.ndarray] = [np.zeros(n)]
        self.actions: list[np.ndarray] = []
        self.terms: list[dict[str, np.ndarray]] = [{}]
        self.series: dict[str, list[np.ndarray]] = {}
        self.running = np.ones(n, dtype=bool)
        self.length = np.zeros(n, dtype=np.int64)
        self.outcome = np.full(n, "truncated", dtype=object)
        self.failure = np.full(n, None, dtype=object)

    @property
    def state(self) -> dict[str, np.ndarray]:
        """The current state's values per sub-env (where each aircraft is when it decides)."""
        return self.rows[-1]

    def decision(self, **values: np.ndarray) -> None:
        for key, value in values.items():
            self.series.setdefault(key, []).append(np.asarray(value))

    def step(
        self, action: np.ndarray, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]
    ) -> np.ndarray:
        """Keep one transition; returns the sub-envs whose first episode ended with it."""
        self.rows.append(_state_rows(info, self.n))
        self.rewards.append(np.asarray(reward, dtype=np.float64))
        self.actions.append(np.asarray(action).reshape(self.n, -1)[:, 0])
        step_terms = info.get("reward_terms", {})  # with Gymnasium's `_name` masks beside the terms
        self.terms.append(
            {k: np.asarray(v, dtype=np.float64) for k, v in step_terms.items() if not k.startswith("_")}
        )
        self.length[self.running] += 1
        terminated = np.asarray(terminated)
        ended = self.running & (terminated | np.asarray(truncated))
        for i in np.flatnonzero(ended):
            self.outcome[i] = _masked(info, "outcome", i) or ("terminated" if terminated[i] else "truncated")
            self.failure[i] = _masked(info, "failure", i)
        self.running &= ~ended
        return ended

    def episodes(
        self, controller: str | np.ndarray, events: list[list[SwitchEvent]] | None = None
    ) -> list[Episode]:
        """The episodes; `controller` one name for all, or (decisions, n) names; `events` per sub-env."""
        wall = time.perf_counter() - self.t0
        n = self.n
        states = {
            k: np.stack([r[k] for r in self.rows]) for k in (*STATE_INFO_KEYS, *WEATHER_INFO_KEYS)
        }  # (T + 1, n)
        reward = np.stack(self.rewards)
        action = np.stack([*self.actions, np.full(n, np.nan)])
        term_names = sorted({k for t in self.terms for k in t})
        term = {k: np.stack([t.get(k, np.zeros(n)) for t in self.terms]) for k in term_names}
        # A series' entry at a final state is NaN: the sub-env had stopped running, or it is the appended row.
        series = {k: np.stack([*v, np.full(n, np.nan)]) for k, v in self.series.items()}
        names = None if isinstance(controller, str) else np.asarray(controller, dtype=object)
        episodes = []
        for i in range(n):
            end = self.length[i] + 1
            lane = (
                np.full(end, controller, dtype=object)
                if names is None
                else np.append(names[: end - 1, i], names[end - 2, i])
            )
            episodes.append(
                Episode(
                    step=np.arange(end),
                    **{k: v[:end, i] for k, v in states.items()},
                    reward=reward[:end, i],
                    action=np.concatenate([action[: end - 1, i], [np.nan]]),
                    controller=lane,
                    **{k: v[:end, i] for k, v in series.items()},
                    reward_terms={k: v[:end, i] for k, v in term.items()},
                    outcome=str(self.outcome[i]),
                    events=None if events is None else events[i],
                    index=i,
                    seed=self.seed + i,
                    failure=self.failure[i],
                    wall_s=wall / n,
                )
            )
        return episodes


def _state_rows(info: dict[str, Any], n: int) -> dict[str, np.ndarray]:
    """The per-state values of every sub-env in one step's info (NaN where not reported, still air where
    the weather is not)."""
    states = {
        k: np.asarray(info[k], dtype=np.float64).reshape(n) if k in info else np.full(n, np.nan)
        for k in STATE_INFO_KEYS
    }
    for k in WEATHER_INFO_KEYS:
        states[k] = np.broadcast_to(np.asarray(weather_value(info, k), dtype=np.float64), (n,))
    return states


def _masked(info: dict[str, Any], key: str, i: int) -> Any:
    """info[key][i] where the vector env marks it present (its `_key` mask), else None."""
    if key not in info or not np.asarray(info.get(f"_{key}", np.ones(i + 1, bool)))[i]:
        return None
    value = info[key][i]
    return None if value is None else str(value)
