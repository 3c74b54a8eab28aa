"""The trainer's metrics: one log interval's window, its metrics record, and the progress bar's line.

A record (one line of metrics.jsonl) holds the counters (step, episodes, updates), the last 100 episodes'
mean return, success and detection rates, the means of the interval's update statistics (`UPDATE_STATS`),
the weights λ_e and λ_a, throughput (env_steps_per_s: decisions/s, grad_steps_per_s), learner_wait_share
(the share of the interval's wall time blocked on the env's step), wall_s and episodes_restarted. The
trainer adds the runaway bounds (`runaway.q_bounds`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from flightuq.agent.sac import UPDATE_STATS


class LogWindow:
    """One log interval: the sum of the update statistics and where its throughput and wait clocks started."""

    def __init__(
        self,
        step: int,
        updates: int,
        sums: list[float] | None = None,
        n_updates: int = 0,
        wait_s: float = 0.0,
        t: float | None = None,
    ) -> None:
        self.sums = np.zeros(len(UPDATE_STATS)) if sums is None else np.array(sums, dtype=float)
        self.n_updates = n_updates
        self.t = time.perf_counter() if t is None else t  # the trainer's clock when the interval opened
        self.step, self.updates, self.wait_s = step, updates, wait_s

    def add(self, stats: list[float]) -> None:
        self.sums += stats
        self.n_updates += 1

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the window (its clocks start again on resume)."""
        return {"sums": self.sums.tolist(), "n_updates": self.n_updates}


def interval_rates(window: LogWindow, step: int, updates: int, wait_s: float, now: float) -> dict[str, float]:
    """env_steps_per_s, grad_steps_per_s and learner_wait_share of the interval from `window` to `now`
    (`wait_s`: the collector's wait clock now)."""
    dt = max(now - window.t, 1e-9)
    return {
        "env_steps_per_s": (step - window.step) / dt,
        "grad_steps_per_s": (updates - window.updates) / dt,
        "learner_wait_share": min(1.0, (wait_s - window.wait_s) / dt),
    }


def metrics_record(
    counters: dict[str, int],
    recent: Iterable[tuple[float, float, float]],
    window: LogWindow,
    weights: dict[str, float],
    rates: dict[str, float],
    wall_s: float,
    episodes_restarted: int,
) -> dict[str, Any]:
    """One metrics record (module docstring): `counters` step, episodes, updates; `recent` the last episodes'
    (return, success, detected) with NaN where not reported; `weights` lambda_e, lambda_a."""
    rec: dict[str, Any] = dict(counters)
    recent = list(recent)
    returns = [r[0] for r in recent]
    rec["return_mean"] = float(np.mean(returns)) if returns else None
    succ = [r[1] for r in recent if not math.isnan(r[1])]
    rec["success_rate"] = float(np.mean(succ)) if succ else None
    det = [r[2] for r in recent if not math.isnan(r[2])]
    rec["detection_rate"] = float(np.mean(det)) if det else None
    # Means over the gradient steps of this interval (the batch means of every update).
    n = window.n_updates
    means = window.sums / n if n else np.full(len(UPDATE_STATS), np.nan)
    rec.update({k: (float(v) if n else None) for k, v in zip(UPDATE_STATS, means, strict=True)})
    rec.update(weights)
    rec.update(rates)
    rec["wall_s"] = wall_s
    rec["episodes_restarted"] = episodes_restarted
    return rec


def progress_bar(total: int, initial: int, enabled: bool) -> Any:
    """The tqdm bar of a run, counting decisions."""
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit="dec",  # a transition is one aircraft's decision
        disable=not enabled,
        mininterval=1.0,
        dynamic_ncols=True,
        smoothing=0.05,
    )


def postfix(rec: dict[str, Any]) -> str:
    """The progress bar's line for a metrics record."""
    succ = "-" if rec["success_rate"] is None else f"{100 * rec['success_rate']:.0f}%"
    ue = "-" if rec["u_e"] is None else f"{rec['u_e']:.3g}"
    wait = f"wait {100 * rec['learner_wait_share']:.0f}%"
    rates = f"{rec['env_steps_per_s']:.0f} dec/s {rec['grad_steps_per_s']:.0f} upd/s {wait}"
    flag = " RUNAWAY" if rec.get("runaway") else ""
    return f"{rates} ep={rec['episodes']} succ={succ} u_e={ue}{flag}"
