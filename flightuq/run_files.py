"""A training run folder: the names of its files and their reading and writing, here, outside
`flightuq.agent`, so that deployment and study code can use them without importing torch. The trainer writes
them; evaluate, deploy, field, sweep and the studies read them through these names and functions.

    config.json          the run's TrainConfig          scenario.json     the resolved scenario
    metrics.jsonl        one record per log interval     evals.jsonl       one per evaluation
    model.safetensors    the final agent                 buffer.npz        its replay buffer
    diverged.json        why the divergence guard stopped the run
    runaway.json         the first metrics record flagged as a runaway
    parent.json          the run a `--init-from` started from
    normalisation.json   the deployment monitor's normalisation statistics (`flightuq deploy`)
    fields/step-<N>.npz  the `--field-steps` snapshots
    checkpoints/         `flightuq.agent.checkpoint`
    training.rrd         the metrics as a Rerun recording (`train --record`)
    train.lock           held (flock) while a trainer writes the folder (`flightuq.agent.train_folder`)

JSON records are written atomically (the old file or the new one, never half); JSONL records are appended
a line at a time, and a last line cut short by a kill is dropped on reading (`fileio.read_jsonl`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightuq.fileio import atomic_write, read_json, read_jsonl

if TYPE_CHECKING:
    from flightuq.scenario import Scenario

CONFIG_FILE = "config.json"
SCENARIO_FILE = "scenario.json"
METRICS_FILE = "metrics.jsonl"
EVALS_FILE = "evals.jsonl"
DIVERGED_FILE = "diverged.json"
PARENT_FILE = "parent.json"
MODEL_FILE = "model.safetensors"
BUFFER_FILE = "buffer.npz"
RUNAWAY_FILE = "runaway.json"
NORMALISATION_FILE = "normalisation.json"
FIELDS_DIR = "fields"
CHECKPOINT_DIR = "checkpoints"
TRAINING_RECORDING = "training.rrd"
LOCK_FILE = "train.lock"
# Every name a run folder may hold: a folder with others is not one of ours.
RUN_ENTRIES = frozenset(
    {
        CONFIG_FILE,
        SCENARIO_FILE,
        METRICS_FILE,
        EVALS_FILE,
        DIVERGED_FILE,
        PARENT_FILE,
        MODEL_FILE,
        BUFFER_FILE,
        RUNAWAY_FILE,
        NORMALISATION_FILE,
        FIELDS_DIR,
        CHECKPOINT_DIR,
        TRAINING_RECORDING,
        LOCK_FILE,
    }
)


def field_file(out: str | Path, target_step: int) -> Path:
    """The field snapshot of `field_steps` entry `target_step` in run folder `out`."""
    return Path(out) / FIELDS_DIR / f"step-{target_step}.npz"


def parse_run_scenario(data: Mapping[str, Any], run: str | Path) -> Scenario:
    """The scenario a run trained on, from the dict it recorded (its scenario.json, or a checkpoint's
    metadata); an error names RUN/scenario.json."""
    from flightuq.scenario import parse_scenario

    return parse_scenario(dict(data), source=f"{run}/{SCENARIO_FILE}")


def write_record(run: str | Path, name: str, record: Any) -> Path:
    """`record` as the JSON file `name` of run folder `run`, atomically."""
    path = Path(run) / name
    atomic_write(path, json.dumps(record, indent=2))
    return path


def read_record(run: str | Path, name: str) -> Any:
    """The JSON file `name` of run folder `run`, or None if there is none; a file that does not read is a
    ConfigError naming it."""
    path = Path(run) / name
    return read_json(path) if path.is_file() else None


def append_line(run: str | Path, name: str, record: dict[str, Any]) -> None:
    """`record` as one more line of the JSONL file `name` of run folder `run`."""
    with (Path(run) / name).open("a") as f:
        f.write(json.dumps(record) + "\n")


def read_lines(run: str | Path, name: str) -> list[Any]:
    """The records of the JSONL file `name` of run folder `run` ([] if there is none)."""
    path = Path(run) / name
    return read_jsonl(path) if path.is_file() else []


def keep_lines(run: str | Path, name: str, keep: Callable[[dict[str, Any]], bool]) -> None:
    """Rewrite the JSONL file `name` of run folder `run` (atomically) with only the records `keep` accepts;
    a missing file becomes an empty one."""
    kept = [r for r in read_lines(run, name) if keep(r)]
    atomic_write(Path(run) / name, "".join(json.dumps(r) + "\n" for r in kept))


def last_logged_step(run: str | Path) -> int:
    """The step of the last metrics record of run folder `run` (0 if none), read from the file's end (a
    sweep asks it of every run, and a long run's metrics file is long)."""
    path = Path(run) / METRICS_FILE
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
