"""Training runs as drawings: metrics against the `train_step` timeline and notes on the run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr

from flightuq.recording.content import paths
from flightuq.recording.content.canvas import Canvas, time_index
from flightuq.recording.transport import columns as fast


@dataclass(frozen=True)
class Metrics:
    """Each metric's values at its training steps (`name -> (steps, values)`)."""

    values: dict[str, tuple[list[int], list[float]]]

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        # Metrics measured at the same steps share one batch.
        batches: dict[tuple[int, ...], fast.RowBatch] = {}
        for name, (steps, values) in self.values.items():
            batch = batches.get(tuple(steps))
            if batch is None:
                batch = batches[tuple(steps)] = fast.RowBatch({"train_step": fast.sequence_index(steps)})
            batch.add(paths.train_metric(name), fast.scalars(np.array(values)))
        return list(batches.values())


@dataclass(frozen=True)
class TrainingNote:
    """A message about the run at one training step."""

    text: str
    train_step: int
    level: str = "INFO"

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        batch = fast.RowBatch(time_index(train_step=self.train_step))
        return [batch.add(f"{paths.EVENTS}/train", fast.as_row(rr.TextLog(self.text, level=self.level)))]
