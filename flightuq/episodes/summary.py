"""Summaries of flown episodes: outcome rates, means, and the Markdown table commands print."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flightuq.episodes.episode import Episode

# The summaries' rate of each episode outcome (task.Task's outcome names).
RATE_KEYS = {
    "success": "success_rate",
    "detected": "detection_rate",
    "truncated": "truncation_rate",
    "failure": "failure_rate",
}


def summarize(episodes: Sequence[Episode]) -> dict[str, Any]:
    """Outcome rates and per-episode means: the one summary of `fly`, `compare`, `evaluate` and the
    training evaluations. A closest approach is None where a scenario has no detector (inf); mean u_e and
    u_a are over all decisions where every episode has them."""
    n = len(episodes)
    returns = np.array([e.episode_return for e in episodes], dtype=float)
    closest = np.array([e.closest_approach_m for e in episodes], dtype=float)
    finite = n > 0 and bool(np.isfinite(closest).all())
    out: dict[str, Any] = {
        "episodes": n,
        **{key: sum(e.outcome == name for e in episodes) / max(n, 1) for name, key in RATE_KEYS.items()},
        "mean_return": float(returns.mean()) if n else 0.0,
        "std_return": float(returns.std()) if n else 0.0,
        "mean_decisions": float(np.mean([e.decisions for e in episodes])) if n else 0.0,
        "mean_closest_approach_m": float(closest.mean()) if finite else None,
        "min_closest_approach_m": float(closest.min()) if finite else None,
    }
    if n and all(e.u_e is not None for e in episodes):
        for name in ("u_e", "u_a"):
            decided = np.concatenate([getattr(e, name)[: e.decisions] for e in episodes])
            out[f"mean_{name}"] = float(decided.mean()) if decided.size else None
    return out


def outcome_table(episodes: Sequence[Episode]) -> str:
    """A Markdown table of episodes and a summary line."""
    lines = [
        "| episode | start heading | outcome | decisions | return | closest approach |",
        "|---:|---:|:---|---:|---:|---:|",
    ]
    for e in episodes:
        closest = e.closest_approach_m
        lines.append(
            f"| {e.index} | {e.start_heading_deg:7.1f}° | {e.outcome} | {e.decisions} | "
            f"{e.episode_return:8.1f} | {closest / 1000:6.1f} km |"
        )
    rates = summarize(episodes)
    closest_mean = rates["mean_closest_approach_m"]
    lines.append("")
    lines.append(
        f"success {rates['success_rate']:.0%}, detected {rates['detection_rate']:.0%}, "
        f"truncated {rates['truncation_rate']:.0%}, failure {rates['failure_rate']:.0%}; "
        f"mean return {rates['mean_return']:.1f}"
        + (f", mean closest approach {closest_mean / 1000:.1f} km" if closest_mean is not None else "")
        + f" over {rates['episodes']} episodes"
    )
    return "\n".join(lines)
