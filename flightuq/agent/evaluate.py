"""Evaluation: fly N episodes with a fixed policy and summarise outcomes (and the critic's uncertainty).

With a vector env (kinematic backend, or any Gymnasium id) the N episodes fly side by side, one per
aircraft, and only each aircraft's first episode counts. The JSBSim backend flies them one after another.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from flightuq.agent.envs import JSBSIM_ID, KINEMATIC_ID, make_vector_env
from flightuq.rollout import outcome_summary

Policy = Callable[[np.ndarray], np.ndarray]  # batch of observations -> batch of env actions
Uncertainty = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def evaluate_policy(
    policy: Policy,
    env_id: str,
    scenario: str,
    episodes: int,
    *,
    seed: int = 0,
    backend: str = "vector",
    uncertainty: Uncertainty | None = None,
    to_agent_action: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[str, Any]:
    """Success/detection rates, mean return and mean closest approach to a detector over `episodes`.

    backend "vector" flies all episodes at once in `env_id`'s vector env; "jsbsim" flies them one by one in
    flightuq/HeadingJSBSim-v0. If `uncertainty` is given, u_e/u_a of every decision (s, pi(s)) are averaged.
    """
    t0 = time.perf_counter()
    if backend == "jsbsim":
        rows = [
            _one_episode(policy, scenario, seed + i, uncertainty, to_agent_action) for i in range(episodes)
        ]
    else:
        rows = _vector_episodes(policy, env_id, scenario, episodes, seed, uncertainty, to_agent_action)
    return _summary(rows, time.perf_counter() - t0, JSBSIM_ID if backend == "jsbsim" else env_id)


def _vector_episodes(policy, env_id, scenario, episodes, seed, uncertainty, to_agent_action) -> list[dict]:
    env = make_vector_env(env_id, episodes, scenario)
    try:
        obs, info = env.reset(seed=seed)
        n = env.num_envs
        running = np.ones(n, dtype=bool)
        ret = np.zeros(n)
        length = np.zeros(n, dtype=np.int64)
        closest = np.asarray(info.get("nearest_detector_m", np.full(n, np.inf)), dtype=float).copy()
        outcome = np.full(n, "truncated", dtype=object)
        u_sum = np.zeros(2)
        decisions = 0
        while running.any():
            action = policy(obs)
            if uncertainty is not None:
                agent_action = action if to_agent_action is None else to_agent_action(action)
                u_e, u_a = uncertainty(obs[running], agent_action[running])
                u_sum += (u_e.sum(), u_a.sum())
            decisions += int(running.sum())
            obs, reward, terminated, truncated, info = env.step(action)
            ret[running] += reward[running]
            length[running] += 1
            if "nearest_detector_m" in info:
                closest[running] = np.minimum(
                    closest[running], np.asarray(info["nearest_detector_m"])[running]
                )
            ended = running & (terminated | truncated)
            for i in np.flatnonzero(ended):
                outcome[i] = _outcome(info, i, bool(terminated[i]))
            running &= ~ended
    finally:
        env.close()
    u_mean = u_sum / max(decisions, 1) if uncertainty is not None else (None, None)
    return [
        {
            "return": ret[i],
            "length": length[i],
            "closest_m": closest[i],
            "outcome": outcome[i],
            "u_e": u_mean[0],
            "u_a": u_mean[1],
        }
        for i in range(n)
    ]


def _one_episode(policy, scenario, seed, uncertainty, to_agent_action) -> dict:
    import flightuq  # noqa: F401  (registers the ids)

    env = gym.make(JSBSIM_ID, scenario=scenario)
    try:
        obs, info = env.reset(seed=seed)
        ret, length, closest = 0.0, 0, float(info.get("nearest_detector_m", np.inf))
        u = np.zeros(2)
        while True:
            action = policy(obs[None])[0]
            if uncertainty is not None:
                agent_action = action if to_agent_action is None else to_agent_action(action)
                u_e, u_a = uncertainty(obs[None], agent_action[None])
                u += (u_e[0], u_a[0])
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            length += 1
            closest = min(closest, float(info.get("nearest_detector_m", np.inf)))
            if terminated or truncated:
                outcome = info.get("outcome", "terminated" if terminated else "truncated")
                break
    finally:
        env.close()
    u_mean = u / length if uncertainty is not None else (None, None)
    return {
        "return": ret,
        "length": length,
        "closest_m": closest,
        "outcome": str(outcome),
        "u_e": u_mean[0],
        "u_a": u_mean[1],
    }


def _outcome(info: dict[str, Any], i: int, terminated: bool) -> str:
    if "outcome" in info and info.get("_outcome", np.ones(1, bool))[i] and info["outcome"][i] is not None:
        return str(info["outcome"][i])
    return "terminated" if terminated else "truncated"


def _summary(rows: list[dict], wall_s: float, env: str) -> dict[str, Any]:
    out: dict[str, Any] = {
        "env": env,
        **outcome_summary(
            [r["outcome"] for r in rows],
            [r["return"] for r in rows],
            [r["length"] for r in rows],
            [r["closest_m"] for r in rows],
        ),
    }
    if rows and rows[0]["u_e"] is not None:
        lengths = np.array([r["length"] for r in rows], dtype=float)
        out["mean_u_e"] = float(np.average([r["u_e"] for r in rows], weights=lengths))
        out["mean_u_a"] = float(np.average([r["u_a"] for r in rows], weights=lengths))
    out["wall_s"] = wall_s
    return out


__all__ = ["JSBSIM_ID", "KINEMATIC_ID", "evaluate_policy"]
