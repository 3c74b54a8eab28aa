"""Recorders of flown episodes (fly, demo, evaluate, deployment) and of backend comparisons."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from flightuq.recording import colors, paths
from flightuq.recording import columns as fast
from flightuq.recording.blueprint import flight_blueprint
from flightuq.recording.geometry import LocalFrame, geodesic_distance_m
from flightuq.recording.recorder import RecorderBase, default_offload, offload_possible, scene_frame
from flightuq.recording.trace import ALL_SERIES, EpisodeTrace, SwitchEvent
from flightuq.scenario import Scenario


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
        values = {k: float(v) for k, v in event.values.items()}
        return cls(
            event.step,
            event.sim_time_s,
            f"switch {event.describe()}",
            "INFO",
            {"event": "switch", "from_mode": event.from_mode, "to_mode": event.to_mode, **values},
        )

    @classmethod
    def outcome(cls, outcome: str, step: int, sim_time_s: float) -> LogEvent:
        level = "INFO" if outcome == "success" else "WARN"
        text = f"outcome: {outcome} at step {step}"
        return cls(step, sim_time_s, text, level, {"event": "outcome", "outcome": outcome})


class _History:
    """An episode's positions, modes and their colours sent so far (its map track is re-sent from them)."""

    def __init__(self) -> None:
        self.lat_lon = np.zeros((0, 2))
        self.mode = np.zeros(0, dtype=str)
        self.colors = np.zeros((0, 4), dtype=np.uint8)
        self.last_local = np.zeros(2)

    @property
    def size(self) -> int:
        return len(self.mode)

    def extend(self, lat_lon: np.ndarray, mode: np.ndarray, rgba: np.ndarray, last_local: np.ndarray) -> None:
        if self.size:
            lat_lon, mode, rgba = (
                np.concatenate(p) for p in ((self.lat_lon, lat_lon), (self.mode, mode), (self.colors, rgba))
            )
        self.lat_lon, self.mode, self.colors, self.last_local = lat_lon, mode, rgba, last_local


def _decision_index(
    step: np.ndarray | list[int], sim_time_s: np.ndarray | list[float], *, rounded: bool = False
) -> dict[str, pa.Array]:
    """The `step` and `sim_time` timelines of some decisions, as a `RowBatch` index."""
    return {"step": fast.sequence_index(step), "sim_time": fast.duration_index(sim_time_s, rounded=rounded)}


def _fill(color: colors.RGBA, n: int) -> np.ndarray:
    return np.tile(np.array(color, dtype=np.uint8), (n, 1))


@functools.cache
def _style_colors(quantity: str) -> fast.Column:
    color = fast.owned(fast.pack_colors(np.array(colors.SERIES_COLORS[quantity])))
    return fast.Column(rr.SeriesLines.descriptor_colors(), color, np.array([1]))


def _series_style(quantity: str, name: str) -> list[fast.Column]:
    """`rr.SeriesLines(colors=<the quantity's colour>, names=name)` as one static row."""
    names = fast.Column(rr.SeriesLines.descriptor_names(), pa.array([name], pa.string()), np.array([1]))
    return [_style_colors(quantity), names]


@functools.cache
def _lane_config(names: tuple[str, ...]) -> tuple[fast.Column, ...]:
    """`rr.StateConfiguration(values=names, colors=<controller colours>)` as one static row."""
    return tuple(
        fast.as_row(
            rr.StateConfiguration(values=list(names), colors=[colors.controller_color(m) for m in names])
        )
    )


class EpisodeBuffer:
    """Per-decision rows of one episode, sent in columns every `flush_every` steps and at the end."""

    def __init__(
        self,
        recorder: FlightRecorder,
        key: str,
        color: colors.RGBA | None,
        flush_every: int,
        auto_switch_events: bool,
    ) -> None:
        self._recorder = recorder
        self.key = key
        self._color = color
        self._flush_every = flush_every
        self._auto_switch_events = auto_switch_events
        # One tuple per decision, its values in `ALL_SERIES` order: one append per step costs less than
        # one per series (the loop calls add_step every decision); flush() turns them into columns.
        self._rows: list[tuple[Any, ...]] = []
        self._sent = 0
        self._last_mode: str | None = None
        self._last_time: tuple[int, float] | None = None  # of the last decision sent
        self._events: list[LogEvent] = []  # automatic switch events, sent with their block
        self.finished = False

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if not self.finished:
            self.finish("interrupted" if exc is not None else None)

    def add_step(
        self,
        *,
        step: int,
        sim_time_s: float,
        lat_deg: float,
        lon_deg: float,
        heading_deg: float,
        altitude_m: float,
        airspeed_mps: float,
        p_d: float,
        reward: float,
        mode: str,
        u_e: float | None = None,
        u_a: float | None = None,
        u_e_norm: float | None = None,
        u_a_norm: float | None = None,
        threshold: float | None = None,
    ) -> None:
        """One decision; see `EpisodeTrace` for the meaning of each value."""
        if self._auto_switch_events and self._last_mode is not None and self._last_mode != mode:
            values = {
                k: float(v)
                for k, v in (
                    ("u_e", u_e),
                    ("u_a", u_a),
                    ("u_e_norm", u_e_norm),
                    ("u_a_norm", u_a_norm),
                    ("threshold", threshold),
                )
                if v is not None
            }
            self._events.append(LogEvent.switch(SwitchEvent(step, sim_time_s, self._last_mode, mode, values)))
        self._rows.append(
            (
                step,
                sim_time_s,
                lat_deg,
                lon_deg,
                heading_deg,
                altitude_m,
                airspeed_mps,
                p_d,
                reward,
                mode,
                u_e,
                u_a,
                u_e_norm,
                u_a_norm,
                threshold,
            )
        )
        self._last_mode = mode
        if len(self._rows) >= self._flush_every:
            self.flush()

    def log_switch(self, event: SwitchEvent) -> None:
        self._recorder.log_switch(self.key, event)

    def flush(self, *, final: bool = False, outcome: str | None = None) -> None:
        if not self._rows:
            return
        rows, self._rows = self._rows, []
        columns = {}
        for name, values in zip(ALL_SERIES, zip(*rows, strict=True), strict=True):
            missing = values.count(None)
            if missing == 0:
                columns[name] = values
            elif missing < len(values):
                raise ValueError(f"episode {self.key}: '{name}' is given on some steps only")
        self._last_time = (rows[-1][0], rows[-1][1])
        trace = EpisodeTrace(**columns)
        events = self._take_events(outcome)
        self._recorder._send_steps(
            self.key, trace, self._color, first=self._sent == 0, final=final, events=events
        )
        self._sent += len(trace)

    def _take_events(self, outcome: str | None) -> list[LogEvent]:
        """The pending switch events, and the outcome at the last decision if given; clears them."""
        events, self._events = self._events, []
        if outcome is not None and self._last_time is not None:
            events.append(LogEvent.outcome(outcome, *self._last_time))
        return events

    def finish(self, outcome: str | None) -> None:
        """Send what is buffered, the final track and the outcome."""
        if self.finished:
            return
        self.finished = True
        if self._rows:
            self.flush(final=True, outcome=outcome)
        elif self._last_time is not None:  # everything was sent already; add the whole-flight track
            self._recorder._log_final_track(self.key, *self._last_time)
            events = self._take_events(outcome)
            if events:
                self._recorder._log_events(self.key, events)
        self._recorder._open_episodes.discard(self)


class FlightRecorder(RecorderBase):
    """Recording of flown episodes (fly, demo, evaluate, deployment): scene, tracks, series, switches.

    `path` is the `.rrd` to write (None: stream only); `connect` a viewer URL to stream to (see
    `check_connect_url`); `spawn` starts a viewer and streams to it. Timelines: `step` (decision index
    within the episode) and `sim_time` (simulated time, a duration). `offload=True` does the logging in a
    child process (to the file and one live viewer at most; None: `recorder.default_offload`, i.e. when
    a core is free for it, see `recorder.OFFLOAD_ENV`; see `offload`).
    """

    def __init__(
        self,
        path: str | Path | None,
        *,
        recording_id: str,
        scenario: Scenario,
        application_id: str = "flightuq",
        connect: str | None = None,
        spawn: bool = False,
        spawn_port: int = 9876,
        map_track_every: int = 25,
        offload: bool | None = None,
    ) -> None:
        if offload is None:
            offload = default_offload(connect, spawn)
        elif offload and not offload_possible(connect, spawn):
            raise ValueError(
                "offload=True streams to one live viewer at most: give connect or spawn, not both"
            )
        remote = dict(
            path=path,
            recording_id=recording_id,
            scenario=scenario,
            application_id=application_id,
            connect=connect,
            spawn=spawn,
            spawn_port=spawn_port,
            map_track_every=map_track_every,
        )
        super().__init__(
            path,
            recording_id=recording_id,
            application_id=application_id,
            blueprint=None if offload else self._blueprint(),
            connect=connect,
            spawn=spawn,
            spawn_port=spawn_port,
            remote=remote if offload else None,
        )
        self.scenario = scenario
        # Building the frame takes ~10 ms (pyproj); an offloading parent only builds it if asked for it.
        self._frame = self._log_scene(scenario) if self._remote is None else None
        self._map_track_every = max(1, int(map_track_every))
        self._open_episodes: set[EpisodeBuffer] = set()
        self._lane_modes: dict[str, set[str]] = {}
        # Earlier positions and modes of episodes still being sent, for their tracks (kept where logged).
        self._histories: dict[str, dict[str, list[Any]]] = {}

    @staticmethod
    def _blueprint() -> rrb.Blueprint:
        return flight_blueprint()

    @property
    def frame(self) -> LocalFrame:
        """The local east/north frame of the scene (`/local/enu`)."""
        if self._frame is None:
            self._frame = scene_frame(self.scenario)
        return self._frame

    # -- episodes --------------------------------------------------------------------------------------

    def log_episode(
        self,
        episode_index: int,
        trace: EpisodeTrace,
        *,
        label: str | None = None,
        color: colors.RGBA | None = None,
    ) -> str:
        """A finished episode in one go; returns its episode key. `color` replaces controller colours."""
        key = paths.episode_key(episode_index, label)
        if self._forward("log_episode", episode_index, trace, label=label, color=color):
            return key
        events = [LogEvent.switch(e) for e in trace.switch_events()]
        if len(trace) and trace.outcome is not None:
            events.append(LogEvent.outcome(trace.outcome, int(trace.step[-1]), float(trace.sim_time_s[-1])))
        if len(trace):
            self._send_steps(key, trace, color, first=True, final=True, events=events)
        elif events:
            self._log_events(key, events)
        return key

    def episode(
        self,
        episode_index: int,
        *,
        label: str | None = None,
        color: colors.RGBA | None = None,
        flush_every: int | None = None,
        auto_switch_events: bool = True,
    ) -> EpisodeBuffer:
        """A buffered episode: call `add_step(...)` per decision, then `finish(outcome)` (or use `with`).

        Rows are sent in columns every `flush_every` steps (default: 25 when streaming to a viewer, so it
        follows along; 1000 when only writing a file, where fewer, larger sends cost less). With
        `auto_switch_events`, a change of `mode` between steps logs a switch event with that step's
        uncertainties (sent with the block of steps it happened in); otherwise call `log_switch` yourself.
        """
        if flush_every is None:
            flush_every = 25 if self.streaming else 1000
        buffer = EpisodeBuffer(
            self, paths.episode_key(episode_index, label), color, max(1, flush_every), auto_switch_events
        )
        self._open_episodes.add(buffer)
        return buffer

    def log_switch(self, key: str | int, event: SwitchEvent) -> None:
        """A controller switch as a TextLog, its values attached as components (for readback)."""
        self._log_events(key, [LogEvent.switch(event)])

    def log_outcome(self, key: str | int, outcome: str, *, step: int, sim_time_s: float) -> None:
        self._log_events(key, [LogEvent.outcome(outcome, step, sim_time_s)])

    def log_event(
        self, key: str | int, text: str, *, step: int, sim_time_s: float, level: str = "INFO"
    ) -> None:
        """Any other rare event of an episode (a failure message, a note from deployment)."""
        self._log_events(key, [LogEvent(step, sim_time_s, text, level, {"event": "note"})])

    def _log_events(self, key: str | int, events: list[LogEvent]) -> None:
        key = paths.episode_key(key) if isinstance(key, int) else key
        if not self._forward("_log_events", key, events):
            fast.send(self._stream, *self._event_batches(key, events))

    def log_field(
        self,
        name: str,
        lat_grid: np.ndarray,
        lon_grid: np.ndarray,
        values: np.ndarray,
        *,
        step: int | None = None,
        sim_time_s: float | None = None,
        value_range: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """An uncertainty field: `values[i, j]` at (`lat_grid[i]`, `lon_grid[j]`), as a colour-mapped image
        (north up, west left) and as coloured points on the map. Returns the image array as logged."""
        return self._log_field(
            name, lat_grid, lon_grid, values, value_range, step=step, sim_time_s=sim_time_s
        )

    def _flush_buffers(self) -> None:
        for buffer in list(self._open_episodes):
            buffer.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        if not self._closed:
            for buffer in list(self._open_episodes):
                buffer.finish("interrupted" if interrupted_by is not None else None)
        super().close(interrupted_by=interrupted_by)

    # -- columns ---------------------------------------------------------------------------------------

    def _send_steps(
        self,
        key: str,
        trace: EpisodeTrace,
        color: colors.RGBA | None,
        *,
        first: bool,
        final: bool = False,
        events: list[LogEvent] | None = None,
    ) -> None:
        """Send a block of consecutive decisions of episode `key` (`first`: its first block) and the
        episode's `events` that happened in it, all in one send."""
        if len(trace) == 0 or self._forward(
            "_send_steps", key, trace, color, first=first, final=final, events=events
        ):
            return
        if first:
            self._histories[key] = _History()
        history = self._histories[key] if not final else self._histories.pop(key)
        self._send_block(key, trace, history, color, first=first, final=final, events=events or [])

    def _send_block(
        self,
        key: str,
        trace: EpisodeTrace,
        history: _History,
        color: colors.RGBA | None,
        *,
        first: bool,
        final: bool,
        events: list[LogEvent],
    ) -> None:
        """`history` holds the episode's earlier positions and modes; this block is added to it."""
        n = len(trace)
        index = _decision_index(trace.step, trace.sim_time_s)
        lat_lon = np.column_stack([trace.lat_deg, trace.lon_deg])
        local = self.frame.to_local(trace.lat_deg, trace.lon_deg)
        point_colors = _fill(color, n) if color is not None else colors.controller_colors(trace.mode)
        static = fast.RowBatch(None)
        # Every entity with a value at each decision of the block goes into one batch.
        rows = fast.RowBatch(index)
        rows.add(paths.map_aircraft(key), fast.geo_points(lat_lon, point_colors))
        rows.add(paths.local_aircraft(key), fast.points2d(local, point_colors))
        for attr, quantity in paths.FLIGHT_SERIES.items():
            values = getattr(trace, attr)
            if values is not None:
                if first and quantity in paths.MIXED_VIEW_SERIES:
                    static.add(paths.series(quantity, key), _series_style(quantity, f"{quantity} {key}"))
                rows.add(paths.series(quantity, key), fast.scalars(values))

        # Track segment i joins decision i-1 to i and is coloured by who flew it (the controller at i-1).
        # The first block has no segment at its first decision: those n-1 rows are a batch of their own.
        track = rows
        if history.size:
            all_local = np.r_[history.last_local[None, :], local]
            all_colors = np.r_[history.colors[-1:], point_colors]
        else:
            all_local, all_colors = local, point_colors
            track = fast.RowBatch({name: values.slice(1) for name, values in index.items()})
        if len(all_local) > 1:
            segments = np.stack([all_local[:-1], all_local[1:]], axis=1)
            track.add(paths.local_track(key), fast.segments2d(segments, all_colors[:-1]))

        # Controller state: one row where the mode changes (and at the episode's first decision).
        controller = None
        changed = np.r_[
            not history.size or trace.mode[0] != history.mode[-1], trace.mode[1:] != trace.mode[:-1]
        ]
        if changed.any():
            self._configure_controller_lane(key, set(trace.mode.tolist()), static)
            idx = pa.array(np.flatnonzero(changed))
            controller = fast.RowBatch({name: values.take(idx) for name, values in index.items()})
            controller.add(
                paths.controller(key), fast.text(rr.StateChange.descriptor_state(), trace.mode[changed])
            )

        # The map view shows only the latest row of an entity, so the track there is the whole flight
        # so far, re-sent every `map_track_every` decisions (a few dozen rows per episode).
        start = history.size
        history.extend(lat_lon, trace.mode, point_colors, local[-1])
        ends = np.arange(start + 1, start + n + 1)
        pick = (ends - 1) % self._map_track_every == 0
        pick &= ends > 1
        if final:
            pick[-1] = True  # the whole flight, at its last decision
        tracks = None
        if pick.any():
            idx = pa.array(np.flatnonzero(pick))
            tracks = fast.RowBatch({name: values.take(idx) for name, values in index.items()})
            tracks.add(paths.map_track(key), self._map_track_columns(history, ends[pick]))
        fast.send(
            self._stream,
            static,
            rows,
            track if track is not rows else None,
            controller,
            tracks,
            *self._event_batches(key, events),
        )

    def _configure_controller_lane(self, key: str, modes: set[str], static: fast.RowBatch) -> None:
        """Static colours for the episode's state lane; re-sent only when a new controller name appears."""
        known = self._lane_modes.get(key)
        if known is not None and modes <= known:
            return
        names = sorted(set(colors.CONTROLLER_COLORS) | (known or set()) | modes)
        self._lane_modes[key] = set(names)
        static.add(paths.controller(key), _lane_config(tuple(names)))

    def _map_track_columns(self, history: _History, ends: np.ndarray) -> list[fast.Column]:
        """One map-track row per entry of `ends`: the first `end` positions, one strip per controller run.

        Strips share their joining point, so the line is unbroken where the controller changes. All rows'
        strips are gathered from the history with one index array.
        """
        modes = history.mode
        run_starts = np.r_[0, np.flatnonzero(modes[1:] != modes[:-1]) + 1]
        # Row r holds the runs that start before its end; strip j runs to the next run's start (inclusive).
        per_row = np.searchsorted(run_starts, ends, side="left")
        row_of_strip = np.repeat(np.arange(len(ends)), per_row)
        strip_in_row = np.arange(len(row_of_strip)) - np.repeat(np.cumsum(per_row) - per_row, per_row)
        a = run_starts[strip_in_row]
        nxt = np.r_[run_starts[1:], len(modes)][strip_in_row] + 1
        b = np.minimum(nxt, ends[row_of_strip])
        lengths = b - a
        gather = np.repeat(a - (np.cumsum(lengths) - lengths), lengths) + np.arange(lengths.sum())
        return fast.geo_line_strings_flat(
            history.lat_lon[gather], lengths, history.colors[a], rr.Radius.ui_points(2.5), per_row
        )

    def _event_batches(self, key: str, events: list[LogEvent]) -> list[fast.RowBatch]:
        """TextLog rows of one episode, one batch per set of extra components (rows that share them)."""
        groups: dict[tuple[str, ...], list[LogEvent]] = {}
        for event in events:
            groups.setdefault(tuple(event.values), []).append(event)
        out = []
        for names, group in groups.items():
            batch = fast.RowBatch(
                _decision_index(
                    [int(e.step) for e in group], [float(e.sim_time_s) for e in group], rounded=True
                )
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

    def _log_final_track(self, key: str, step: int, sim_time_s: float) -> None:
        """The whole-flight map track of an episode whose rows were all sent already."""
        if self._forward("_log_final_track", key, step, sim_time_s):
            return
        history = self._histories.pop(key)
        batch = fast.RowBatch(_decision_index([step], [sim_time_s]))
        batch.add(paths.map_track(key), self._map_track_columns(history, np.array([history.size])))
        fast.send(self._stream, batch)

    def _send_series(self, entity: str, step: np.ndarray, sim_time_s: np.ndarray, values: np.ndarray) -> None:
        """One scalar per decision on `entity`."""
        if not self._forward("_send_series", entity, step, sim_time_s, values):
            batch = fast.RowBatch(_decision_index(step, sim_time_s))
            fast.send(self._stream, batch.add(entity, fast.scalars(values)))


class CompareRecorder(FlightRecorder):
    """Compare runs: the same episode flown by several backends, tracks side by side and their divergence."""

    @staticmethod
    def _blueprint() -> rrb.Blueprint:
        return flight_blueprint(compare=True)

    def log_comparison(self, episode_index: int, traces: Mapping[str, EpisodeTrace]) -> dict[str, np.ndarray]:
        """Log each backend's trace (coloured by backend) and the geodesic distance in metres between the
        first backend's track and each other one's at the same decision. Returns those distances."""
        if len(traces) < 2:
            raise ValueError(f"log_comparison needs at least two backends, got {list(traces)}")
        names = list(traces)
        for i, name in enumerate(names):
            self.log_episode(
                episode_index,
                traces[name],
                label=name,
                color=colors.BACKEND_COLORS[i % len(colors.BACKEND_COLORS)],
            )
        ref = traces[names[0]]
        out = {}
        for name in names[1:]:
            other = traces[name]
            n = min(len(ref), len(other))
            dist = geodesic_distance_m(ref.lat_deg[:n], ref.lon_deg[:n], other.lat_deg[:n], other.lon_deg[:n])
            entity = f"{paths.DIVERGENCE}/{name}_vs_{names[0]}/{paths.episode_key(episode_index)}"
            self._send_series(entity, ref.step[:n], ref.sim_time_s[:n], dist)
            out[name] = dist
        return out
