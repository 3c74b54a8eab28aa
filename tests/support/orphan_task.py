"""Tasks for a study pool's worker in tests/test_pool_worker.py (importable by a spawned worker)."""

from __future__ import annotations

import time
from pathlib import Path


def wait_for_a_stop(marker: str) -> None:
    """Sleep until interrupted; say so in `marker` (a training run stops with a checkpoint there)."""
    try:
        time.sleep(600)
    except KeyboardInterrupt:
        Path(marker).write_text("interrupted")
        raise
