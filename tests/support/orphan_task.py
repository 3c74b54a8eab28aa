"""A task for a study pool's worker in tests/test_pool_worker.py (importable by a spawned worker)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

from flightuq.agent.train_signals import StopRequest


def stop_as_training_does(marker: str) -> None:
    """Wait for a stop request as a training run does (`StopRequest`); write the signal's name to `marker`."""
    with StopRequest(say=lambda _line: None) as stop:
        while not stop.requested:
            time.sleep(0.05)
        Path(marker).write_text(signal.Signals(stop.signum).name)
