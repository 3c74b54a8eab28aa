"""One run of a sweep in its folder: what state it is in, and training or resuming it there.

A run is done when its model is saved at the planned step count, or when it stopped for good (the
divergence guard's `diverged.json`, or a runaway with `stop_on_runaway`); partial when it has a readable
checkpoint (it resumes from it); fresh otherwise (a folder left without a checkpoint starts again). Both
backends call `execute` in the process that trains; the driver writes the `MARKER` record afterwards.
The trainer itself writes the field snapshots (fields/step-<N>.npz) and runaway.json.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.run_files import DIVERGED_FILE, MODEL_FILE, RUNAWAY_FILE, last_logged_step
from flightuq.study.grid import RunSpec

MARKER = "sweep-run.json"
LOG = "sweep.log"
TERMINAL = ("diverged", "runaway")


def read_marker(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None


def state(folder: Path, spec: RunSpec) -> str:
    """The run's state: "done", "partial" or "fresh" (module docstring)."""
    marker = read_marker(folder) or {}
    if marker.get("status") in TERMINAL or (folder / DIVERGED_FILE).is_file():
        return "done"
    if spec.config.stop_on_runaway and (folder / RUNAWAY_FILE).is_file():
        return "done"
    if (folder / MODEL_FILE).is_file() and last_logged_step(folder) >= spec.config.total_steps:
        return "done"
    if checkpoint_paths(folder):
        return "partial"
    return "fresh"


def execute(
    spec: RunSpec,
    folder: Path,
    *,
    on_step: Callable[[int], None] | None = None,
    after_log: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Train `spec` in `folder` (fresh or resumed); returns {status, step, resumed_from, wall_s, message}.
    `on_step(step)` after each metrics record; `after_log()` then too (the trainer writes nothing during
    it). Errors other than a divergence or a runaway stop propagate."""
    from flightuq.agent.train import Trainer, TrainingDiverged, TrainingRunaway

    t0 = time.perf_counter()
    current = state(folder, spec)
    if current == "fresh" and folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    log = (folder / LOG).open("a")

    def say(line: str) -> None:
        log.write(line + "\n")
        log.flush()

    try:
        trainer = Trainer(spec.config, folder, resume=current == "partial", say=say)
        resumed_from = trainer.step if current == "partial" else None

        def on_log(record: dict[str, Any]) -> None:
            if on_step is not None:
                on_step(int(record["step"]))
            if after_log is not None:
                after_log()

        status, message = "finished", ""
        try:
            trainer.run(on_log=on_log)
        except TrainingRunaway as e:
            status, message = "runaway", str(e)
        except TrainingDiverged as e:
            status, message = "diverged", str(e)
        finally:
            trainer.close()  # a JSBSim run's workers: the pool process trains the next run
        say(f"{status} at step {trainer.step}" + (f": {message}" if message else ""))
        return {
            "status": status,
            "step": trainer.step,
            "resumed_from": resumed_from,
            "wall_s": time.perf_counter() - t0,
            "message": message,
        }
    finally:
        log.close()
