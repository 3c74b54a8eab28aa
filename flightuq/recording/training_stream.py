"""A training run streamed to Rerun: every log interval's metrics, and u_e/u_a field snapshots as it
learns.

`TrainingStream` is the trainer's `on_log` callback, writing to a `flightuq.recording.TrainingRecorder`.
Metric names are the trainer's; two are renamed to the names the training layout groups by (α,
throughput). Every `field_every` environment steps it evaluates the agent's uncertainty field over the
scenario (the paper's Figure 3: the same heatmap at 100 k, 200 k, ... steps).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from flightuq.callables import Policy, Uncertainty
from flightuq.episodes.fields import scenario_grid, uncertainty_field
from flightuq.scenario import Scenario

if TYPE_CHECKING:
    from flightuq.recording import TrainingRecorder

RENAMED = {"entropy_coef": "alpha", "env_steps_per_s": "steps_per_s"}
NOT_METRICS = ("step",)


class TrainingStream:
    def __init__(
        self,
        recorder: TrainingRecorder,
        scenario: Scenario | None,
        policy: Policy,
        uncertainty: Uncertainty,
        field_every: int,
    ) -> None:
        self.recorder = recorder
        self.scenario = scenario
        self.policy = policy
        self.uncertainty = uncertainty
        self.field_every = field_every
        self._next_field = field_every
        self._grid = scenario_grid(scenario, n_lat=21, n_lon=41) if scenario is not None else None

    def __call__(self, record: Mapping[str, Any]) -> None:
        step = int(record["step"])
        metrics = {
            RENAMED.get(k, k): v
            for k, v in record.items()
            if k not in NOT_METRICS and (v is None or isinstance(v, int | float))
        }
        self.recorder.log_metrics(step, metrics)
        if self._grid is not None and self.field_every > 0 and step >= self._next_field:
            self.log_fields(step)
            self._next_field = (step // self.field_every + 1) * self.field_every

    def log_fields(self, step: int) -> None:
        assert self._grid is not None and self.scenario is not None
        lat, lon = self._grid
        field = uncertainty_field(self.policy, self.uncertainty, self.scenario, lat, lon, headings=8)
        self.recorder.log_field("u_e", lat, lon, field.u_e, train_step=step)
        self.recorder.log_field("u_a", lat, lon, field.u_a, train_step=step)
