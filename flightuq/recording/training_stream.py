"""A training run streamed to Rerun: every log interval's metrics, and the trainer's u_e/u_a field snapshots.

`TrainingStream` is the trainer's `on_log` callback, writing to a `flightuq.recording.TrainingRecorder`.
Metric names are the trainer's; two are renamed to the names the training layout groups by (α,
throughput). The fields are the ones the trainer itself writes at `--field-steps` (`RUN/fields/step-N.npz`,
the paper's Figure 3 on the trainer's grid): each is drawn once, at the step it was taken, as soon as it
exists. This module computes no field of its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flightuq.recording import TrainingRecorder

RENAMED = {"entropy_coef": "alpha", "env_steps_per_s": "steps_per_s"}
NOT_METRICS = ("step",)


class TrainingStream:
    def __init__(self, recorder: TrainingRecorder, fields_dir: Path) -> None:
        self.recorder = recorder
        self.fields_dir = Path(fields_dir)
        self._drawn: set[Path] = set()

    def __call__(self, record: Mapping[str, Any]) -> None:
        metrics = {
            RENAMED.get(k, k): v
            for k, v in record.items()
            if k not in NOT_METRICS and (v is None or isinstance(v, int | float))
        }
        self.recorder.log_metrics(int(record["step"]), metrics)
        self.log_new_fields()

    def log_new_fields(self) -> None:
        """Draw the snapshots the trainer has written since the last call."""
        from flightuq.episodes.fields import load_field

        for path in sorted(self.fields_dir.glob("step-*.npz")):
            if path in self._drawn:
                continue
            field, _, extra = load_field(path)
            step = int(extra["step"])  # the step it was taken at (its --field-steps target or just past it)
            self.recorder.log_field("u_e", field.lat_deg, field.lon_deg, field.u_e, train_step=step)
            self.recorder.log_field("u_a", field.lat_deg, field.lon_deg, field.u_a, train_step=step)
            self._drawn.add(path)
