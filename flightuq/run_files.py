"""The files of a training run folder, by name: here, outside `flightuq.agent`, so that deployment and study code
can name them without importing torch. The trainer writes them; evaluate, deploy, field and the studies read
them through these names."""

from __future__ import annotations

from pathlib import Path

CONFIG_FILE = "config.json"  # the run's TrainConfig (TrainConfig.to_dict)
METRICS_FILE = "metrics.jsonl"  # one line per logged step
EVALS_FILE = "evals.jsonl"  # one line per evaluation
DIVERGED_FILE = "diverged.json"  # why the divergence guard stopped the run
PARENT_FILE = "parent.json"  # the run a `--init-from` started from
MODEL_FILE = "model.safetensors"
BUFFER_FILE = "buffer.npz"
RUNAWAY_FILE = "runaway.json"
FIELDS_DIR = "fields"  # the `--field-steps` snapshots


def field_file(out: str | Path, target_step: int) -> Path:
    """The field snapshot of `field_steps` entry `target_step` in run folder `out`."""
    return Path(out) / FIELDS_DIR / f"step-{target_step}.npz"
