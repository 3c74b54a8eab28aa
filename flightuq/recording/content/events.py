"""Rare events as TextLog rows: controller switches, outcomes, notes, and a run's interruption."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import pyarrow as pa
import rerun as rr

from flightuq.episodes.episode import SwitchEvent
from flightuq.recording.content import paths
from flightuq.recording.content.canvas import Canvas, decision_index
from flightuq.recording.transport import columns as fast


@dataclass(frozen=True)
class LogEvent:
    """One TextLog row of an episode's events; `values` are extra components (for readback)."""

    step: int
    sim_time_s: float
    text: str
    level: str
    values: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def switch(cls, event: SwitchEvent) -> LogEvent:
        """The switch's text names its position and reason; both are components too where known."""
        values: dict[str, Any] = {
            "event": "switch",
            "from_controller": event.from_controller,
            "to_controller": event.to_controller,
            **{k: float(v) for k, v in event.values.items()},
        }
        if not (math.isnan(event.lat_deg) or math.isnan(event.lon_deg)):
            values |= {"lat_deg": float(event.lat_deg), "lon_deg": float(event.lon_deg)}
        if event.reason:
            values["reason"] = event.reason
        return cls(event.step, event.sim_time_s, f"switch {event.describe()}", "INFO", values)

    @classmethod
    def outcome(cls, outcome: str, step: int, sim_time_s: float) -> LogEvent:
        level = "INFO" if outcome == "success" else "WARN"
        text = f"outcome: {outcome} at step {step}"
        return cls(step, sim_time_s, text, level, {"event": "outcome", "outcome": outcome})

    @classmethod
    def note(cls, text: str, step: int, sim_time_s: float, level: str = "INFO") -> LogEvent:
        return cls(step, sim_time_s, text, level, {"event": "note"})


def event_batches(key: str, events: list[LogEvent] | tuple[LogEvent, ...]) -> list[fast.RowBatch]:
    """TextLog rows of one episode, one batch per set of extra components (rows that share them)."""
    groups: dict[tuple[str, ...], list[LogEvent]] = {}
    for event in events:
        groups.setdefault(tuple(event.values), []).append(event)
    out = []
    for names, group in groups.items():
        batch = fast.RowBatch(
            decision_index([int(e.step) for e in group], [float(e.sim_time_s) for e in group], rounded=True)
        )
        columns = [
            fast.Column(rr.TextLog.descriptor_text(), pa.array([e.text for e in group], pa.string())),
            fast.Column(rr.TextLog.descriptor_level(), pa.array([e.level for e in group], pa.string())),
        ]
        columns += [
            fast.Column(fast.any_value_descriptor(name), fast.any_values([e.values[name] for e in group]))
            for name in names
        ]
        out.append(batch.add(paths.events(key), columns))
    return out


@dataclass(frozen=True)
class EpisodeEvents:
    """Events of episode `key` sent on their own (a switch or note logged outside a block of steps)."""

    key: str
    events: tuple[LogEvent, ...]

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        return event_batches(self.key, self.events)


@dataclass(frozen=True)
class RunInterrupted:
    """Why the run stopped before closing its recorder, once for the whole recording."""

    why: str

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        text = rr.TextLog(f"run interrupted: {self.why}", level="WARN")
        return [fast.RowBatch(None).add(f"{paths.EVENTS}/run", fast.as_row(text))]
