"""One run of a sweep in its folder: what state it is in, and training or resuming it there.

A run is done when its model is saved at the planned step count, or when it stopped for good (the
divergence guard's `diverged.json`, or a runaway with `stop_on_runaway`); partial when it has a readable
checkpoint (it resumes from it); fresh otherwise (a folder left without a checkpoint starts again). Both
backends call `execute` in the process that trains; the driver writes the `MARKER` record afterwards.

Where the trainer does not take `field_steps` / `stop_on_runaway` yet (`grid.PENDING_FIELDS`), the log
callback provides them: the u_e/u_a field is evaluated at the first log record at or after each field step
and written to fields/step-<step>.npz (the trainer's announced format), and a runaway stops the run with
runaway.json {step, q_mean, bounds}.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.fileio import atomic_open, atomic_write
from flightuq.study import runaway
from flightuq.study.grid import RunSpec

MARKER = "sweep-run.json"
LOG = "sweep.log"
FIELDS_DIR = "fields"
# Headings each field cell is averaged over (the paper: "averaging over all possible orientations").
FIELD_HEADINGS = 16
TERMINAL = ("diverged", "runaway")


class RunawayStop(Exception):
    """Raised from the log callback to stop a runaway run (see the module docstring)."""


def field_file(folder: Path, step: int) -> Path:
    return folder / FIELDS_DIR / f"step-{step}.npz"


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def last_step(folder: Path) -> int:
    """Step of the last metrics record (0 if none), read from the file's end."""
    path = folder / "metrics.jsonl"
    if not path.is_file():
        return 0
    with path.open("rb") as f:
        f.seek(0, 2)
        f.seek(max(0, f.tell() - 4096))
        lines = [ln for ln in f.read().splitlines() if ln.strip()]
    for line in reversed(lines):
        try:
            return int(json.loads(line)["step"])
        except (ValueError, KeyError):
            continue  # a partial first line of the window, or a line being written
    return 0


def read_marker(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None


def stops_on_runaway(spec: RunSpec) -> bool:
    return bool(getattr(spec.config, "stop_on_runaway", spec.pending.get("stop_on_runaway", False)))


def state(folder: Path, spec: RunSpec) -> str:
    """The run's state: "done", "partial" or "fresh" (module docstring)."""
    marker = read_marker(folder) or {}
    if marker.get("status") in TERMINAL or (folder / "diverged.json").is_file():
        return "done"
    if stops_on_runaway(spec) and (folder / "runaway.json").is_file():
        return "done"
    if (folder / "model.safetensors").is_file() and last_step(folder) >= spec.config.total_steps:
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
    it). Errors other than a divergence propagate."""
    from flightuq.agent.train import Trainer, TrainingDiverged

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
        hook = _LogHook(trainer, spec, folder, on_step, after_log)
        status, message = "finished", ""
        try:
            trainer.run(on_log=hook)
        except TrainingDiverged as e:
            status, message = "diverged", str(e)
        except RunawayStop as e:
            status, message = "runaway", str(e)
        if status != "runaway" and stops_on_runaway(spec) and (folder / "runaway.json").is_file():
            status = "runaway"  # the trainer's own stop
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


class _LogHook:
    """The trainer's `on_log`: progress, the pending field snapshots and runaway stop, then `after_log`."""

    def __init__(
        self,
        trainer: Any,
        spec: RunSpec,
        folder: Path,
        on_step: Callable[[int], None] | None,
        after_log: Callable[[], None] | None,
    ) -> None:
        self.trainer, self.folder, self.on_step, self.after_log = trainer, folder, on_step, after_log
        native = {k for k in ("field_steps", "stop_on_runaway") if hasattr(trainer.config, k)}
        steps = () if "field_steps" in native else spec.pending.get("field_steps", ())
        self.field_steps = sorted(s for s in steps if s > trainer.step)
        self.stop = "stop_on_runaway" not in native and spec.pending.get("stop_on_runaway", False)
        self.bounds = None
        if trainer.scenario is not None:
            self.bounds = runaway.return_bounds(trainer.scenario.to_dict(), trainer.config.agent.gamma)
        else:
            self.field_steps = []  # fields need a flightuq scenario

    def __call__(self, record: dict[str, Any]) -> None:
        step = int(record["step"])
        if self.field_steps and step >= self.field_steps[0]:
            while self.field_steps and step >= self.field_steps[0]:
                self.field_steps.pop(0)
            save_field(self.folder, step, self.trainer)
        if self.on_step is not None:
            self.on_step(step)
        if self.after_log is not None:
            self.after_log()
        q = record.get("q_mean")
        if self.stop and self.bounds is not None and q is not None and runaway.outside(q, self.bounds):
            info = {"step": step, "q_mean": q, "bounds": list(self.bounds)}
            atomic_write(self.folder / "runaway.json", json.dumps(info, indent=2))
            raise RunawayStop(f"mean Q {q:.3g} left the returns' range {self.bounds} at step {step}")


def save_field(folder: Path, step: int, trainer: Any) -> Path:
    """The trainer's agent's u_e/u_a field over its scenario's grid, as fields/step-<step>.npz."""
    from flightuq.agent.uncertainty import policy_uncertainty
    from flightuq.episodes.fields import policy_field, scenario_grid

    agent, scenario = trainer.agent, trainer.scenario
    lat, lon = scenario_grid(scenario)
    source = lambda obs: policy_uncertainty(agent.actor, agent.critic, obs)  # noqa: E731
    field = policy_field(source, scenario, lat, lon, headings=FIELD_HEADINGS)
    return write_field(field_file(folder, step), field, step)


def write_field(path: Path, field: Any, step: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path) as f:
        np.savez(
            f,
            lat_deg=field.lat_deg,
            lon_deg=field.lon_deg,
            headings_deg=field.headings_deg,
            u_e=field.u_e,
            u_a=field.u_a,
            step=np.int64(step),
        )
    return path
