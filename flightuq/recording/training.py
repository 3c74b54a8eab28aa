"""Recorder of training runs: metrics against `train_step` and field snapshots."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import rerun as rr

from flightuq.recording import columns as fast
from flightuq.recording import paths
from flightuq.recording.blueprint import training_blueprint
from flightuq.recording.recorder import RecorderBase
from flightuq.scenario import Scenario


class TrainingRecorder(RecorderBase):
    """Training metrics against the `train_step` timeline, plus field snapshots at their steps.

    Metrics are grouped into views by name (see `paths.TRAIN_GROUPS`: u_e, u_a, lambda_e; names containing
    "loss"; alpha; success_rate; steps_per_s; anything else under "other"). They are buffered and sent in
    columns every `flush_every` calls of `log_metrics`, at least every `flush_interval_s` seconds of wall
    time while streaming to a viewer (so it follows along), and on close.
    """

    def __init__(
        self,
        path: str | Path | None,
        *,
        recording_id: str,
        scenario: Scenario | None = None,
        application_id: str = "flightuq",
        connect: str | None = None,
        spawn: bool = False,
        spawn_port: int = 9876,
        flush_every: int = 100,
        flush_interval_s: float = 2.0,
    ) -> None:
        super().__init__(
            path,
            recording_id=recording_id,
            application_id=application_id,
            blueprint=training_blueprint(),
            connect=connect,
            spawn=spawn,
            spawn_port=spawn_port,
        )
        self.frame = self._log_scene(scenario) if scenario is not None else None
        self._flush_every = max(1, int(flush_every))
        self._pending: dict[str, tuple[list[int], list[float]]] = {}
        self._calls = 0
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()

    def log_metrics(
        self, train_step: int, metrics: Mapping[str, float | None] | None = None, **more: float | None
    ) -> None:
        """Metric values at one training step; None values are left out (a metric not measured then)."""
        for name, value in {**(metrics or {}), **more}.items():
            if value is None:
                continue
            steps, values = self._pending.setdefault(name, ([], []))
            steps.append(int(train_step))
            values.append(float(value))
        self._calls += 1
        if self._calls % self._flush_every == 0 or (
            self.streaming and time.monotonic() - self._last_flush >= self._flush_interval_s
        ):
            self._flush_buffers()

    def log_field(
        self,
        name: str,
        lat_grid: np.ndarray,
        lon_grid: np.ndarray,
        values: np.ndarray,
        *,
        train_step: int,
        value_range: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """A field snapshot at `train_step`; see `FlightRecorder.log_field`."""
        return self._log_field(name, lat_grid, lon_grid, values, value_range, train_step=train_step)

    def log_event(self, text: str, *, train_step: int, level: str = "INFO") -> None:
        self._set_time(train_step=train_step)
        self._stream.log(f"{paths.EVENTS}/train", rr.TextLog(text, level=level))

    def _flush_buffers(self) -> None:
        self._last_flush = time.monotonic()
        pending, self._pending = self._pending, {}
        # Metrics measured at the same steps share one batch; all batches go in one send.
        batches: dict[tuple[int, ...], fast.RowBatch] = {}
        for name, (steps, values) in pending.items():
            batch = batches.get(tuple(steps))
            if batch is None:
                batch = batches[tuple(steps)] = fast.RowBatch({"train_step": fast.sequence_index(steps)})
            batch.add(paths.train_metric(name), fast.scalars(np.array(values)))
        fast.send(self._stream, *batches.values())
