"""`--runs-on ray`: each run a Ray task that trains in its own temporary folder on whichever node it lands,
and streams its results back to the driver, which writes them into the sweep folder.

No shared filesystem: the task is a generator yielding ("step", n) after each metrics record, ("partial",
bundle) whenever a new checkpoint appeared (the files changed since the last bundle), and finally ("final",
{bundle, outcome}). The driver installs each bundle into the run's folder as it arrives (`bundle.install`),
so an interrupted sweep still holds the newest checkpoint; resuming sends that partial folder to the task.
What stays on a worker: nothing once the task ends (its temporary folder is removed; its log is in the run
folder's sweep.log).
"""

from __future__ import annotations

import contextlib
import os
import queue
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.ray_cluster import join_ray
from flightuq.study.bundle import install, pack, stamps
from flightuq.study.grid import RunSpec
from flightuq.study.pool import POLL_S, Job, OnDone, failed, worker_info
from flightuq.study.progress import SweepProgress
from flightuq.study.runs import execute


def run_ray(
    jobs: list[Job],
    *,
    address: str | None,
    workers: int,
    cpus_per_run: float,
    progress: SweepProgress,
    on_done: OnDone,
) -> None:
    """Train `jobs` as Ray tasks (module docstring) on the cluster at `address`, or on a local instance
    of `workers` CPUs (an instance this process already joined is used as it is)."""
    ray, started = join_ray("--runs-on ray", address, workers)
    streams = {}
    try:
        task = ray.remote(num_cpus=cpus_per_run, max_retries=0)(train_task)
        for job in jobs:
            partial = pack(job.folder)[0] if checkpoint_paths(job.folder) else None
            streams[task.remote(job.spec.to_dict(), partial)] = job
        pending = list(streams)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
            for stream in ready:
                job = streams[stream]
                try:
                    kind, payload = ray.get(next(stream))
                except StopIteration:
                    continue
                except Exception as e:  # the task raised (Ray wraps it) or its worker died
                    on_done(job, failed(getattr(e, "cause", None) or e))
                    continue
                if kind == "final":
                    install(payload["bundle"], job.folder)
                    on_done(job, payload["outcome"])
                    continue
                if kind == "step":
                    progress.advance(job.spec.key, payload)
                else:
                    install(payload, job.folder)
                pending.append(stream)
    except BaseException:
        for stream in streams:  # Ctrl-C: stop the tasks; each run's newest checkpoint is here already
            with contextlib.suppress(Exception):
                ray.cancel(stream, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def train_task(spec: dict[str, Any], partial: bytes | None) -> Iterator[tuple[str, Any]]:
    """The Ray task (module docstring): train in a fresh temporary folder, the driver's partial run
    unpacked into it first when given."""
    home = os.getcwd()
    work = tempfile.mkdtemp(prefix="flightuq-sweep-")
    os.chdir(work)  # nothing of the run is written relative to the driver's working directory
    try:
        folder = Path(work) / "run"
        if partial is not None:
            install(partial, folder)
        yield from _stream(RunSpec.from_dict(spec), folder)
    finally:
        os.chdir(home)
        shutil.rmtree(work, ignore_errors=True)


def _stream(spec: RunSpec, folder: Path) -> Iterator[tuple[str, Any]]:
    """Train in a thread; yield its messages as they come (the generator must stay in the task's thread)."""
    messages: queue.Queue[tuple[str, Any] | None] = queue.Queue()
    shipped = {"stamps": stamps(folder) if folder.exists() else {}, "checkpoints": _checkpoints(folder)}

    def after_log() -> None:  # called by the trainer's thread between writes
        now = _checkpoints(folder)
        if now - shipped["checkpoints"]:
            data, shipped["stamps"] = pack(folder, shipped["stamps"])
            shipped["checkpoints"] = now
            messages.put(("partial", data))

    result: dict[str, Any] = {}

    def train() -> None:
        try:
            result["outcome"] = execute(
                spec, folder, on_step=lambda s: messages.put(("step", s)), after_log=after_log
            )
        except BaseException as e:
            result["error"] = e
        finally:
            messages.put(None)

    thread = threading.Thread(target=train, name="flightuq-train", daemon=True)
    thread.start()
    while (message := messages.get()) is not None:
        yield message
    thread.join()
    if "error" in result:
        raise result["error"]
    data, _ = pack(folder, shipped["stamps"])
    yield "final", {"bundle": data, "outcome": {**result["outcome"], "worker": worker_info()}}


def _checkpoints(folder: Path) -> set[int]:
    return {step for step, _, _ in checkpoint_paths(folder)} if folder.exists() else set()
