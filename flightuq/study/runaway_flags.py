"""Runaway critics in a run folder: the trainer's flag where it wrote one, else the trainer's own test
(`flightuq.agent.runaway`) made again on the logged metrics, for runs of a trainer that did not flag them.

Adapter only: the agent's `return_range` takes a `Scenario` (old runs keep it as scenario.json, a dict), and
`q_bounds` takes the interval's statistics by name (an old record lacking one passes None, which the bound
counts as 0, as it does before the first update).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from flightuq.agent.runaway import QBounds, ReturnRange, q_bounds, return_range


def returns_of(scenario: Mapping[str, Any] | None, gamma: float, run: str | Path) -> ReturnRange | None:
    """The agent's `ReturnRange` of run `run`'s scenario.json at discount `gamma` (None without one)."""
    if scenario is None:
        return None
    from flightuq.run_files import parse_run_scenario

    return return_range(parse_run_scenario(scenario, run), gamma)


def first_runaway(
    metrics: Iterable[Mapping[str, Any]], returns: ReturnRange | None, lambda_a: float = 0.0
) -> dict[str, Any] | None:
    """The first record the trainer flagged (`runaway`), or, in records without the flag, the first outside
    `q_bounds` of `returns`: {step, q_mean, q_low, q_high, what, source}; None if none."""
    for rec in metrics:
        q = rec.get("q_mean")
        if "runaway" in rec:
            if rec["runaway"]:
                flagged = QBounds(rec["q_low"], rec["q_high"], rec["u_e_high"])
                found = {k: rec[k] for k in ("step", "q_mean", "q_low", "q_high")}
                return {**found, "what": flagged.verdict(q, rec.get("u_e")), "source": "trainer"}
            continue
        if returns is None:
            continue
        bounds = q_bounds(
            returns,
            lambda_e=float(rec.get("lambda_e") or 0.0),
            lambda_a=float(rec.get("lambda_a", lambda_a)),
            u_e=rec.get("u_e"),
            u_a=rec.get("u_a"),
            entropy_coef=rec.get("entropy_coef"),
            log_prob=rec.get("log_prob"),
        )
        what = bounds.verdict(None if q is None else float(q), rec.get("u_e"))
        if what is not None:
            found = {"step": rec["step"], "q_mean": q, "q_low": bounds.q_low, "q_high": bounds.q_high}
            return {**found, "what": what, "source": "study"}
    return None
