"""Fly episodes of a single env with a controller, collecting what tables, reports and recordings need."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

Controller = Callable[[np.ndarray], np.ndarray]  # observation (size,) -> action (1,)

# The summaries' rate of each episode outcome (task.Task's outcome names).
RATE_KEYS = {
    "success": "success_rate",
    "detected": "detection_rate",
    "truncated": "truncation_rate",
    "failure": "failure_rate",
}

# Per-decision values kept from `info` (the position is where the aircraft was when it decided).
TRACE_KEYS = (
    "decision",
    "sim_time_s",
    "lat_deg",
    "lon_deg",
    "heading_deg",
    "altitude_m",
    "airspeed_mps",
    "bank_deg",
    "p_d",
)


@dataclass
class EpisodeResult:
    """One flown episode. `trace` arrays have one entry per decision plus the final state."""

    index: int
    seed: int | None
    start_heading_deg: float
    outcome: str
    decisions: int
    episode_return: float
    closest_approach_m: float
    wall_s: float
    trace: dict[str, np.ndarray] = field(repr=False)
    actions: np.ndarray = field(repr=False)
    failure: str | None = None

    def summary(self) -> dict[str, Any]:
        return {
            "episode": self.index,
            "seed": self.seed,
            "start_heading_deg": self.start_heading_deg,
            "outcome": self.outcome,
            "decisions": self.decisions,
            "return": self.episode_return,
            "closest_approach_m": self.closest_approach_m,
            "wall_s": self.wall_s,
            "failure": self.failure,
        }


def fly_episode(
    env: gym.Env,
    controller: Controller,
    *,
    index: int = 0,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    actions: np.ndarray | None = None,
) -> EpisodeResult:
    """Fly until the episode ends. With `actions`, replay them (open loop) instead of asking the controller;
    when they run out the controller takes over."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    rows, observations = [info], [obs]
    rewards, taken = [0.0], []
    outcome, failure = "truncated", None
    while True:
        k = len(taken)
        action = actions[k] if actions is not None and k < len(actions) else controller(obs)
        action = np.asarray(action, dtype=np.float32).reshape(1)
        obs, reward, terminated, truncated, info = env.step(action)
        taken.append(float(action[0]))
        rows.append(info)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            outcome = info.get("outcome", "truncated")
            failure = info.get("failure")
            break
    wall = time.perf_counter() - t0
    trace = {key: np.array([r[key] for r in rows], dtype=np.float64) for key in TRACE_KEYS}
    trace["reward"] = np.array(rewards)
    if (uncertainty := getattr(controller, "uncertainty", None)) is not None:
        # The critics' view of each decision as the policy would take it (the final state's too), in one batch.
        batch = np.array(observations)
        trace["u_e"], trace["u_a"] = uncertainty(batch, np.atleast_2d(controller(batch)))
    return EpisodeResult(
        index=index,
        seed=seed,
        start_heading_deg=float(rows[0]["heading_deg"]),
        outcome=outcome,
        decisions=len(taken),
        episode_return=float(np.sum(rewards)),
        closest_approach_m=float(np.min([r["nearest_detector_m"] for r in rows])),
        wall_s=wall,
        trace=trace,
        actions=np.array(taken, dtype=np.float32),
        failure=failure,
    )


def outcome_summary(
    outcomes: Sequence[str], returns: Sequence[float], decisions: Sequence[int], closest_m: Sequence[float]
) -> dict[str, Any]:
    """Outcome rates and per-episode means: the one summary of `fly`, `compare`, `evaluate` and the
    training evaluations. A closest approach is None where a scenario has no detector (inf)."""
    n = len(outcomes)
    returns, closest = np.asarray(returns, dtype=float), np.asarray(closest_m, dtype=float)
    finite = n > 0 and bool(np.isfinite(closest).all())
    return {
        "episodes": n,
        **{key: sum(o == name for o in outcomes) / max(n, 1) for name, key in RATE_KEYS.items()},
        "mean_return": float(returns.mean()) if n else 0.0,
        "std_return": float(returns.std()) if n else 0.0,
        "mean_decisions": float(np.mean(decisions)) if n else 0.0,
        "mean_closest_approach_m": float(closest.mean()) if finite else None,
        "min_closest_approach_m": float(closest.min()) if finite else None,
    }


def outcome_rates(results: list[EpisodeResult]) -> dict[str, Any]:
    """`outcome_summary` of flown episodes."""
    return outcome_summary(
        [r.outcome for r in results],
        [r.episode_return for r in results],
        [r.decisions for r in results],
        [r.closest_approach_m for r in results],
    )


def outcome_table(results: list[EpisodeResult]) -> str:
    """A Markdown table of episodes and a summary line."""
    lines = [
        "| episode | start heading | outcome | decisions | return | closest approach |",
        "|---:|---:|:---|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r.index} | {r.start_heading_deg:7.1f}° | {r.outcome} | {r.decisions} | "
            f"{r.episode_return:8.1f} | {r.closest_approach_m / 1000:6.1f} km |"
        )
    rates = outcome_rates(results)
    lines.append("")
    lines.append(
        f"success {rates['success_rate']:.0%}, detected {rates['detection_rate']:.0%}, "
        f"truncated {rates['truncation_rate']:.0%}, failure {rates['failure_rate']:.0%}; "
        f"mean return {rates['mean_return']:.1f}, mean closest approach "
        f"{rates['mean_closest_approach_m'] / 1000:.1f} km over {rates['episodes']} episodes"
    )
    return "\n".join(lines)


def to_trace(result: EpisodeResult, mode: str = "policy") -> Any:
    """The episode as the recorder's `EpisodeTrace` (one controller throughout)."""
    from flightuq.recording.trace import EpisodeTrace

    t = result.trace
    n = len(t["decision"])
    return EpisodeTrace(
        step=t["decision"].astype(np.int64),
        sim_time_s=t["sim_time_s"],
        lat_deg=t["lat_deg"],
        lon_deg=t["lon_deg"],
        heading_deg=t["heading_deg"],
        altitude_m=t["altitude_m"],
        airspeed_mps=t["airspeed_mps"],
        p_d=t["p_d"],
        reward=t["reward"],
        mode=np.full(n, mode, dtype=object),
        outcome=result.outcome,
        u_e=t.get("u_e"),
        u_a=t.get("u_a"),
    )
