"""Stopping a training run at a step boundary on Ctrl-C (SIGINT) or SIGTERM (what Slurm, Ray and Kubernetes
send before they kill a job).

While `StopRequest` is entered (in the main thread), a first SIGINT or SIGTERM only sets `requested`: the
trainer finishes the current step, writes a checkpoint (a checkpoint of a half-done update would not resume
exactly) and raises `Stopped`. A second signal raises `Stopped` at once. A signal that was being ignored
stays ignored. `Stopped` is a KeyboardInterrupt, so whatever handles Ctrl-C handles SIGTERM too; its
`signum` says which: `flightuq train` exits 130 after SIGINT and 143 (128 + 15) after SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
NOTES = {
    signal.SIGINT: "Ctrl-C: stopping after this step with a checkpoint (Ctrl-C again to stop at once)",
    signal.SIGTERM: "SIGTERM: stopping after this step with a checkpoint (a second SIGTERM stops at once)",
}
INTERRUPT_NOTE = NOTES[signal.SIGINT]


class Stopped(KeyboardInterrupt):
    """Training stopped by a signal; `signum` is SIGINT or SIGTERM."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopRequest:
    """SIGINT and SIGTERM handlers for the time the `with` block runs (module docstring)."""

    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.signum: int | None = None  # the first signal received
        # The handlers replaced; getsignal's None (one not installed from Python) is put back as the default.
        self._previous: dict[int, Any] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def stop(self) -> None:
        """Raise `Stopped` for the signal received (call only where `requested`)."""
        assert self.signum is not None
        raise Stopped(self.signum)

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for signum in SIGNALS:
                previous = signal.getsignal(signum)
                if previous is not signal.SIG_IGN:
                    self._previous[signum] = previous
                    signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, signal.SIG_DFL if previous is None else previous)
        self._previous = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise Stopped(signum)
        self.signum = signum
        self.say(NOTES[signal.Signals(signum)])
