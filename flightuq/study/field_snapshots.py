"""Field snapshots a run did not write, computed from its kept checkpoints (runs of a trainer without
`field_steps`, e.g. an older study's), cached in the report's folder so a rerun of the report is cheap. They
are written as the trainer writes its own (`flightuq.episodes.fields.save_field`, array `step`).

A checkpoint is loaded through `load_agent` on a view of the run folder that holds only that checkpoint as
its model (symlinks), so the agent is built exactly as for a finished run.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.study.data import FieldSnapshot, RunData


def checkpoint_near(folder: Path, step: int, tolerance: int) -> tuple[int, Path, Path] | None:
    """The kept checkpoint (step, file, buffer) nearest `step` within `tolerance` steps."""
    found = [c for c in checkpoint_paths(folder) if abs(c[0] - step) <= tolerance]
    return min(found, key=lambda c: abs(c[0] - step)) if found else None


def fill_fields(
    run: RunData, steps: tuple[int, ...], cache: Path, say: Callable[[str], None] = print
) -> list[int]:
    """Add to `run.fields` the snapshots at `steps` it lacks, from the cache or its checkpoints; returns
    the steps still missing (no checkpoint near them)."""
    missing = []
    for step in steps:
        if run.snapshot(step) is not None:
            continue
        tolerance = run.snapshot_tolerance(step)
        cached = sorted(cache.glob("step-*.npz"))
        hit = next((p for p in cached if abs(_step_of(p) - step) <= tolerance), None)
        if hit is None and run.folder is not None and run.scenario is not None:
            near = checkpoint_near(run.folder, step, tolerance)
            if near is not None:
                say(f"{run.key}: field at step {near[0]} from its checkpoint")
                hit = compute_field(run, near[1], near[2], cache / f"step-{near[0]}.npz", near[0])
        if hit is None:
            missing.append(step)
            continue
        snap = FieldSnapshot.load(hit)
        run.fields[snap.step] = snap
    return missing


def compute_field(run: RunData, checkpoint: Path, buffer: Path, out: Path, step: int) -> Path:
    from flightuq.agent.config import TrainConfig, field_grid_shape
    from flightuq.agent.trained import load_agent
    from flightuq.episodes.fields import policy_field, save_field, scenario_grid
    from flightuq.run_files import BUFFER_FILE, MODEL_FILE, parse_run_scenario

    assert run.scenario is not None
    scenario = parse_run_scenario(run.scenario, run.key)
    with tempfile.TemporaryDirectory(prefix="flightuq-ckpt-") as view:
        (Path(view) / MODEL_FILE).symlink_to(checkpoint.resolve())
        (Path(view) / BUFFER_FILE).symlink_to(buffer.resolve())
        agent = load_agent(view)
        # The trainer's own snapshot grid and headings, so computed and written snapshots compare
        n_lat, n_lon = field_grid_shape(str(run.config.get("field_grid", TrainConfig.field_grid)))
        headings = int(run.config.get("field_headings", TrainConfig.field_headings))
        lat, lon = scenario_grid(scenario, n_lat=n_lat, n_lon=n_lon)
        field = policy_field(agent.uncertainty_at, scenario, lat, lon, headings=headings)
    out.parent.mkdir(parents=True, exist_ok=True)
    metadata = {"step": step, "grid": [n_lat, n_lon], "headings": headings, "checkpoint": checkpoint.name}
    return save_field(out, field, metadata, step=np.int64(step))


def _step_of(path: Path) -> int:
    return int(path.stem.split("-", 1)[1])
