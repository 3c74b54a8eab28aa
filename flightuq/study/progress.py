"""The sweep's one progress bar: env steps over all runs (so its rate is the sweep's env steps/s and its
ETA the sweep's), with runs done / failed of the total beside it."""

from __future__ import annotations

from collections.abc import Iterable

from flightuq.study.grid import RunSpec


class SweepProgress:
    def __init__(self, runs: Iterable[RunSpec], *, enabled: bool = True) -> None:
        from tqdm import tqdm

        runs = list(runs)
        self.total_runs = len(runs)
        self.steps = {r.key: 0 for r in runs}
        self.totals = {r.key: r.config.total_steps for r in runs}
        self.done = self.failed = 0
        self.bar = tqdm(
            total=sum(self.totals.values()),
            unit="step",
            unit_scale=True,
            disable=not enabled,
            mininterval=1.0,
            dynamic_ncols=True,
            smoothing=0.1,
        )
        self._postfix()

    @property
    def trained(self) -> int:
        """Env steps done over all runs (this invocation's and before)."""
        return sum(self.steps.values())

    @property
    def total(self) -> int:
        """Env steps the sweep will have trained when it ends, as far as known now."""
        return sum(self.totals.values())

    def start(self, key: str, step: int) -> None:
        """A run's step count where it starts (a resumed or finished run's steps count as done before the
        clock: the bar's rate is what this invocation trains)."""
        self.steps[key] = min(step, self.totals[key])
        self.bar.n = self.bar.last_print_n = self.trained
        self.bar.refresh()

    def advance(self, key: str, step: int) -> None:
        step = min(step, self.totals[key])
        gained = step - self.steps[key]
        if gained > 0:
            self.steps[key] = step
            self.bar.update(gained)

    def finish(self, key: str, ok: bool) -> None:
        """A run ended: what it did not train (it stopped early, failed, or was done before) leaves the
        total, so the ETA does not wait for it and the rate does not count it."""
        self.done += ok
        self.failed += not ok
        self.totals[key] = self.steps[key]
        self.bar.total = self.total
        self._postfix()

    def write(self, line: str) -> None:
        if self.bar.disable:
            print(line)
        else:
            self.bar.write(line)

    def close(self) -> None:
        self.bar.close()

    def _postfix(self) -> None:
        failed = f", {self.failed} failed" if self.failed else ""
        self.bar.set_postfix_str(f"runs {self.done}/{self.total_runs} done{failed}", refresh=True)
