"""What every drawing shares: the `Drawing` protocol, the `Canvas` it draws on and the time index.

A drawing is plain data (an episode block, a field, some metrics) whose `draw(canvas)` turns it into the
row batches to send, with no I/O. Whatever sends them (`transport.stream.StreamWriter`, in this process or
in a child) calls the same `draw`, so a recording's content does not depend on where it is written. The
canvas holds what earlier drawings left for later ones: the scene's local frame, and per episode still
being sent its track so far and the lane and series styles already sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pyarrow as pa

from flightuq.recording.content.geometry import LocalFrame
from flightuq.recording.transport import columns as fast


class Drawing(Protocol):
    def draw(self, canvas: Canvas) -> list[fast.RowBatch]: ...


@dataclass
class EpisodeState:
    """An episode's positions, controllers and their colours drawn so far (its map track is re-drawn from
    them), and the controller names and reward terms whose styles were sent."""

    lat_lon: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    controller: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.uint8))
    last_local: np.ndarray = field(default_factory=lambda: np.zeros(2))
    lane: frozenset[str] = frozenset()
    styled_terms: frozenset[str] = frozenset()

    @property
    def size(self) -> int:
        return len(self.controller)

    def extend(
        self, lat_lon: np.ndarray, controller: np.ndarray, rgba: np.ndarray, last_local: np.ndarray
    ) -> None:
        if self.size:
            lat_lon = np.concatenate((self.lat_lon, lat_lon))
            controller = np.concatenate((self.controller, controller))
            rgba = np.concatenate((self.colors, rgba))
        self.lat_lon, self.controller, self.colors, self.last_local = lat_lon, controller, rgba, last_local


@dataclass
class Canvas:
    """`frame`: the scene's local east/north frame (None: a recording without a scene); the map track is
    re-drawn every `map_track_every` decisions."""

    frame: LocalFrame | None = None
    map_track_every: int = 25
    episodes: dict[str, EpisodeState] = field(default_factory=dict)

    def local(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
        if self.frame is None:
            raise ValueError("this recording has no scenario, so no local frame to draw episodes in")
        return self.frame.to_local(lat_deg, lon_deg)


def decision_index(
    step: np.ndarray | list[int], sim_time_s: np.ndarray | list[float], *, rounded: bool = False
) -> dict[str, pa.Array]:
    """The `step` and `sim_time` timelines of some decisions, as a `RowBatch` index; `rounded` as
    `set_time` rounds (rows that are logged one at a time: events, fields)."""
    return {"step": fast.sequence_index(step), "sim_time": fast.duration_index(sim_time_s, rounded=rounded)}


def time_index(
    *, step: int | None = None, sim_time_s: float | None = None, train_step: int | None = None
) -> dict[str, pa.Array] | None:
    """The index of one row at the times given, or None (static) when none is."""
    index = {}
    if step is not None:
        index["step"] = fast.sequence_index([int(step)])
    if sim_time_s is not None:
        index["sim_time"] = fast.duration_index([float(sim_time_s)], rounded=True)
    if train_step is not None:
        index["train_step"] = fast.sequence_index([int(train_step)])
    return index or None
