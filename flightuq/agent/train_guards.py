"""The trainer's runaway check: each metrics record gets the bounds the scenario's returns allow its
critics (`runaway.q_bounds`: q_low, q_high, u_e_high) and whether it left them (`runaway`); the first record
flagged becomes runaway.json. (The divergence guard, a non-finite loss or parameter, is the trainer's own:
it stops the run at once.)"""

from __future__ import annotations

from typing import Any

from flightuq.agent.runaway import RECORD_KEYS, ReturnRange, q_bounds


def check_runaway(
    returns: ReturnRange | None, rec: dict[str, Any], lambda_e: float, lambda_a: float
) -> str | None:
    """Put q_low, q_high, u_e_high and runaway into `rec`; the verdict (None: in bounds, or no scenario)."""
    if returns is None:
        rec.update(q_low=None, q_high=None, u_e_high=None, runaway=False)
        return None
    bounds = q_bounds(
        returns,
        lambda_e=lambda_e,
        lambda_a=lambda_a,
        u_e=rec["u_e"],
        u_a=rec["u_a"],
        entropy_coef=rec["entropy_coef"],
        log_prob=rec["log_prob"],
    )
    verdict = bounds.verdict(rec["q_mean"], rec["u_e"])
    rec.update(q_low=bounds.q_low, q_high=bounds.q_high, u_e_high=bounds.u_e_high)
    rec["runaway"] = verdict is not None
    return verdict


def runaway_record(rec: dict[str, Any], verdict: str, stopped: bool, last_good: str) -> dict[str, Any]:
    """runaway.json for the first record flagged."""
    record = {k: rec[k] for k in RECORD_KEYS}
    record.update(updates=rec["updates"], what=verdict, stopped=stopped, last_good_checkpoint=last_good)
    return record
