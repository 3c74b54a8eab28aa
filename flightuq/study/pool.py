"""`--runs-on local`: runs in a pool of worker processes, each training in the driver's sweep folder.

Workers are spawned (not forked: the driver has torch loaded, and a fork of its thread pools can hang) and
each uses one torch thread. Progress is read from the runs' metrics.jsonl, which the workers append to.
A worker whose driver is gone stops (`pool_worker.stop_when_orphaned`).
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from flightuq.run_files import last_logged_step
from flightuq.study.grid import RunSpec
from flightuq.study.pool_worker import init_worker
from flightuq.study.progress import SweepProgress
from flightuq.study.runs import execute

POLL_S = 1.0


@dataclass(frozen=True)
class Job:
    spec: RunSpec
    folder: Path


OnDone = Callable[[Job, dict[str, Any]], None]


def worker_info() -> dict[str, Any]:
    return {"host": socket.gethostname(), "pid": os.getpid(), "cwd": os.getcwd()}


def run_local(jobs: list[Job], workers: int, progress: SweepProgress, on_done: OnDone) -> None:
    """Train `jobs` on `workers` processes; `on_done(job, outcome)` as each ends (outcome status "failed"
    with the error for a run that raised)."""
    pool = ProcessPoolExecutor(max(1, workers), mp_context=get_context("spawn"), initializer=init_worker)
    try:
        futures = {pool.submit(_work, job.spec.to_dict(), str(job.folder)): job for job in jobs}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for future in pending:
                job = futures[future]
                progress.advance(job.spec.key, last_logged_step(job.folder))
            for future in finished:
                job = futures[future]
                error = future.exception()
                on_done(job, future.result() if error is None else failed(error))
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)  # workers got the same Ctrl-C; checkpoints stay
        raise
    pool.shutdown()


def failed(error: BaseException) -> dict[str, Any]:
    """The outcome of a run that raised: the error in one line (a FlightUQError's message is one)."""
    text = str(error).strip().splitlines()
    return {"status": "failed", "message": f"{type(error).__name__}: {text[0] if text else ''}"}


def _work(spec: dict[str, Any], folder: str) -> dict[str, Any]:
    return {**execute(RunSpec.from_dict(spec), Path(folder)), "worker": worker_info()}
