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
from flightuq.episodes.episode import Episode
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
    t0 = time.perf_counter()
    controller.reset(seed)
    obs, info = env.reset(seed=seed)
    n = env.num_envs
    rows = [_state_rows(info, n)]
    rewards, actions, terms, u_rows = [np.zeros(n)], [], [{}], []
    running = np.ones(n, dtype=bool)
    length = np.zeros(n, dtype=np.int64)
    outcome = np.full(n, "truncated", dtype=object)
    failure = np.full(n, None, dtype=object)
    while running.any():
        action = np.asarray(controller.act(obs), dtype=np.float32).reshape(n, -1)
        if uncertainty is not None:
            agent_action = action if to_agent_action is None else to_agent_action(action)
            u = np.full((2, n), np.nan)
            u[:, running] = uncertainty(obs[running], agent_action[running])
            u_rows.append(u)
        obs, reward, terminated, truncated, info = env.step(action)
        rows.append(_state_rows(info, n))
        rewards.append(np.asarray(reward, dtype=np.float64))
        actions.append(action[:, 0])
        step_terms = info.get("reward_terms", {})  # with Gymnasium's `_name` masks beside the terms
        terms.append(
            {k: np.asarray(v, dtype=np.float64) for k, v in step_terms.items() if not k.startswith("_")}
        )
        length[running] += 1
        ended = running & (np.asarray(terminated) | np.asarray(truncated))
        for i in np.flatnonzero(ended):
            outcome[i] = _masked(info, "outcome", i) or ("terminated" if terminated[i] else "truncated")
            failure[i] = _masked(info, "failure", i)
        running &= ~ended
    wall = time.perf_counter() - t0
    states = {k: np.stack([r[k] for r in rows]) for k in (*STATE_INFO_KEYS, *WEATHER_INFO_KEYS)}  # (T + 1, n)
    reward = np.stack(rewards)
    action = np.stack([*actions, np.full(n, np.nan)])
    term_names = sorted({k for t in terms for k in t})
    term = {k: np.stack([t.get(k, np.zeros(n)) for t in terms]) for k in term_names}
    u = np.stack([*u_rows, np.full((2, n), np.nan)]) if u_rows else None  # (T + 1, 2, n)
    name = controller.decided_by()
    episodes = []
    for i in range(n):
        end = length[i] + 1
        # u's entry at a final state is NaN: the sub-env had stopped running, or it is the appended row.
        uncertainties = {} if u is None else {"u_e": u[:end, 0, i], "u_a": u[:end, 1, i]}
        episodes.append(
            Episode(
                step=np.arange(end),
                **{k: v[:end, i] for k, v in states.items()},
                reward=reward[:end, i],
                action=np.concatenate([action[: end - 1, i], [np.nan]]),
                controller=np.full(end, name, dtype=object),
                **uncertainties,
                reward_terms={k: v[:end, i] for k, v in term.items()},
                outcome=str(outcome[i]),
                index=i,
                seed=seed + i,
                failure=failure[i],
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
