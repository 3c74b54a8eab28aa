"""Recorder of training runs: metrics against `train_step` and field snapshots."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path

from flightuq.recording.base import RecorderBase
from flightuq.recording.content.blueprint import training_blueprint
from flightuq.recording.content.canvas import Canvas
from flightuq.recording.content.scene import Scene, scene_frame
from flightuq.recording.content.training import Metrics, TrainingNote
from flightuq.scenario import Scenario


class TrainingRecorder(RecorderBase):
    """Training metrics against the `train_step` timeline, plus field snapshots at their steps, drawn in
    this process (a training step costs far more than its metrics' drawing).

    Metrics are grouped into views by name (see `paths.TRAIN_GROUPS`: u_e, u_a, lambda_e; names containing
    "loss"; alpha; success_rate; steps_per_s; anything else under "other"). They are buffered and drawn
    every `flush_every` calls of `log_metrics`, at least every `flush_interval_s` seconds of wall time
    while streaming to a viewer (so it follows along), and on close. With a `scenario`, its scene is drawn
    under the fields.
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
        self.frame = scene_frame(scenario) if scenario is not None else None
        super().__init__(
            path,
            recording_id=recording_id,
            application_id=application_id,
            blueprint=training_blueprint,
            canvas=Canvas(self.frame),
            connect=connect,
            spawn=spawn,
            spawn_port=spawn_port,
            offload=False,
        )
        if scenario is not None:
            self._draw(Scene(scenario))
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

    def log_event(self, text: str, *, train_step: int, level: str = "INFO") -> None:
        self._draw(TrainingNote(text, train_step, level))

    def _flush_buffers(self) -> None:
        self._last_flush = time.monotonic()
        pending, self._pending = self._pending, {}
        if pending:
            self._draw(Metrics(pending))
