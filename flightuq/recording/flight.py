"""Recorders of flown episodes (fly, demo, evaluate, deployment) and of backend comparisons."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flightuq.recording import colors, paths
from flightuq.recording import columns as fast
from flightuq.recording.blueprint import flight_blueprint
from flightuq.recording.geometry import LocalFrame, geodesic_distance_m
from flightuq.recording.recorder import RecorderBase, _values, default_offload, offload_possible, scene_frame
from flightuq.recording.trace import ALL_SERIES, EpisodeTrace, SwitchEvent
from flightuq.scenario import Scenario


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
        self._columns: dict[str, list[Any]] = {name: [] for name in ALL_SERIES}
        self._sent = 0
        self._last_mode: str | None = None
        self._last_time: tuple[int, float] | None = None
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
            self.log_switch(SwitchEvent(step, sim_time_s, self._last_mode, mode, values))
        c = self._columns
        c["step"].append(step)
        c["sim_time_s"].append(sim_time_s)
        c["lat_deg"].append(lat_deg)
        c["lon_deg"].append(lon_deg)
        c["heading_deg"].append(heading_deg)
        c["altitude_m"].append(altitude_m)
        c["airspeed_mps"].append(airspeed_mps)
        c["p_d"].append(p_d)
        c["reward"].append(reward)
        c["mode"].append(mode)
        c["u_e"].append(u_e)
        c["u_a"].append(u_a)
        c["u_e_norm"].append(u_e_norm)
        c["u_a_norm"].append(u_a_norm)
        c["threshold"].append(threshold)
        self._last_mode = mode
        self._last_time = (step, sim_time_s)
        if len(c["step"]) >= self._flush_every:
            self.flush()

    def log_switch(self, event: SwitchEvent) -> None:
        self._recorder.log_switch(self.key, event)

    def flush(self, *, final: bool = False) -> None:
        if not self._columns["step"]:
            return
        columns = {}
        for name, values in self._columns.items():
            missing = values.count(None)
            if missing == 0:
                columns[name] = values
            elif missing < len(values):
                raise ValueError(f"episode {self.key}: '{name}' is given on some steps only")
        self._columns = {name: [] for name in self._columns}
        trace = EpisodeTrace(**columns)
        self._recorder._send_steps(self.key, trace, self._color, first=self._sent == 0, final=final)
        self._sent += len(trace)

    def finish(self, outcome: str | None) -> None:
        """Send what is buffered, the final track and the outcome."""
        if self.finished:
            return
        self.finished = True
        if self._columns["step"]:
            self.flush(final=True)
        elif self._last_time is not None:  # everything was sent already; add the whole-flight track
            self._recorder._log_final_track(self.key, self._color, *self._last_time)
        if self._last_time is not None and outcome is not None:
            step, sim_time_s = self._last_time
            self._recorder.log_outcome(self.key, outcome, step=step, sim_time_s=sim_time_s)
        self._recorder._open_episodes.discard(self)


class FlightRecorder(RecorderBase):
    """Recording of flown episodes (fly, demo, evaluate, deployment): scene, tracks, series, switches.

    `path` is the `.rrd` to write (None: stream only); `connect` a viewer URL to stream to (see
    `check_connect_url`); `spawn` starts a viewer and streams to it. Timelines: `step` (decision index
    within the episode) and `sim_time` (simulated time, a duration). `offload=True` does the logging in a
    child process (file-only recorders; default `recorder.OFFLOAD_BY_DEFAULT`; see `offload`).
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
            offload = default_offload(path, connect, spawn)
        elif offload and not offload_possible(path, connect, spawn):
            raise ValueError("offload=True needs a file path and no live viewer (connect=None, spawn=False)")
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
        self._send_steps(key, trace, color, first=True, final=True)
        for event in trace.switch_events():
            self.log_switch(key, event)
        if len(trace) and trace.outcome is not None:
            self.log_outcome(
                key, trace.outcome, step=int(trace.step[-1]), sim_time_s=float(trace.sim_time_s[-1])
            )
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
        uncertainties; otherwise call `log_switch` yourself.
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
        key = paths.episode_key(key) if isinstance(key, int) else key
        if self._forward("log_switch", key, event):
            return
        self._set_time(step=event.step, sim_time_s=event.sim_time_s)
        self._stream.log(
            paths.events(key),
            rr.TextLog(f"switch {event.describe()}", level="INFO"),
            _values(
                event="switch",
                from_mode=event.from_mode,
                to_mode=event.to_mode,
                **{k: float(v) for k, v in event.values.items()},
            ),
        )

    def log_outcome(self, key: str | int, outcome: str, *, step: int, sim_time_s: float) -> None:
        key = paths.episode_key(key) if isinstance(key, int) else key
        if self._forward("log_outcome", key, outcome, step=step, sim_time_s=sim_time_s):
            return
        level = "INFO" if outcome == "success" else "WARN"
        self._set_time(step=step, sim_time_s=sim_time_s)
        self._stream.log(
            paths.events(key),
            rr.TextLog(f"outcome: {outcome} at step {step}", level=level),
            _values(event="outcome", outcome=outcome),
        )

    def log_event(
        self, key: str | int, text: str, *, step: int, sim_time_s: float, level: str = "INFO"
    ) -> None:
        """Any other rare event of an episode (a failure message, a note from deployment)."""
        key = paths.episode_key(key) if isinstance(key, int) else key
        if self._forward("log_event", key, text, step=step, sim_time_s=sim_time_s, level=level):
            return
        self._set_time(step=step, sim_time_s=sim_time_s)
        self._stream.log(paths.events(key), rr.TextLog(text, level=level), _values(event="note"))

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
        self, key: str, trace: EpisodeTrace, color: colors.RGBA | None, *, first: bool, final: bool = False
    ) -> None:
        """Send a block of consecutive decisions of episode `key` (`first`: its first block)."""
        if len(trace) == 0 or self._forward("_send_steps", key, trace, color, first=first, final=final):
            return
        if first:
            self._histories[key] = {"lat_deg": [], "lon_deg": [], "mode": []}
        history = self._histories[key] if not final else self._histories.pop(key)
        self._send_block(key, trace, history, color, first=first, final=final)

    def _send_block(
        self,
        key: str,
        trace: EpisodeTrace,
        history: dict[str, list[Any]],
        color: colors.RGBA | None,
        *,
        first: bool,
        final: bool,
    ) -> None:
        """`history` holds the episode's earlier positions and modes; this block is added to it."""
        n = len(trace)
        send = self._stream.send_columns
        times = self._times(trace.step, trace.sim_time_s)
        lat_lon = np.column_stack([trace.lat_deg, trace.lon_deg])
        local = self.frame.to_local(trace.lat_deg, trace.lon_deg)
        point_colors = (
            np.tile(np.array(color, dtype=np.uint8), (n, 1))
            if color is not None
            else colors.controller_colors(trace.mode)
        )
        send(paths.map_aircraft(key), times, fast.geo_points(lat_lon, point_colors))
        send(paths.local_aircraft(key), times, fast.points2d(local, point_colors))

        # Track segment i joins decision i-1 to i and is coloured by who flew it (the controller at i-1).
        prev_lat = history["lat_deg"][-1] if history["lat_deg"] else None
        all_local = (
            local
            if prev_lat is None
            else np.r_[self.frame.to_local(np.array([prev_lat]), np.array([history["lon_deg"][-1]])), local]
        )
        all_modes = trace.mode if prev_lat is None else np.r_[np.array([history["mode"][-1]]), trace.mode]
        if len(all_local) > 1:
            segments = np.stack([all_local[:-1], all_local[1:]], axis=1)
            seg_colors = (
                np.tile(np.array(color, dtype=np.uint8), (len(segments), 1))
                if color is not None
                else colors.controller_colors(all_modes[:-1])
            )
            offset = 0 if prev_lat is not None else 1
            seg_times = self._times(trace.step[offset:], trace.sim_time_s[offset:])
            send(paths.local_track(key), seg_times, fast.segments2d(segments, seg_colors))

        for attr, quantity in paths.FLIGHT_SERIES.items():
            values = getattr(trace, attr)
            if values is not None:
                if first and quantity in paths.MIXED_VIEW_SERIES:
                    self._stream.log(
                        paths.series(quantity, key),
                        rr.SeriesLines(colors=colors.SERIES_COLORS[quantity], names=f"{quantity} {key}"),
                        static=True,
                    )
                send(paths.series(quantity, key), times, fast.scalars(values))

        # Controller state: one row where the mode changes (and at the episode's first decision).
        prev_mode = history["mode"][-1] if history["mode"] else None
        changed = np.r_[trace.mode[0] != prev_mode, trace.mode[1:] != trace.mode[:-1]]
        if first or prev_mode is None:
            changed[0] = True
        if changed.any():
            self._configure_controller_lane(key, set(trace.mode.tolist()))
            idx = np.flatnonzero(changed)
            send(
                paths.controller(key),
                self._times(trace.step[idx], trace.sim_time_s[idx]),
                rr.StateChange.columns(state=trace.mode[idx].tolist()),
            )

        # The map view shows only the latest row of an entity, so the track there is the whole flight
        # so far, re-sent every `map_track_every` decisions (a few dozen rows per episode).
        start = len(history["lat_deg"])
        history["lat_deg"].extend(trace.lat_deg.tolist())
        history["lon_deg"].extend(trace.lon_deg.tolist())
        history["mode"].extend(trace.mode.tolist())
        rows = [i for i in range(n) if (start + i) % self._map_track_every == 0 and start + i > 0]
        if final and (not rows or rows[-1] != n - 1):
            rows.append(n - 1)  # the whole flight, at its last decision
        if rows:
            self._send_map_tracks(
                key, history, color, [start + i + 1 for i in rows], trace.step[rows], trace.sim_time_s[rows]
            )

    def _configure_controller_lane(self, key: str, modes: set[str]) -> None:
        """Static colours for the episode's state lane; re-sent only when a new controller name appears."""
        known = self._lane_modes.get(key)
        if known is not None and modes <= known:
            return
        names = sorted(set(colors.CONTROLLER_COLORS) | (known or set()) | modes)
        self._lane_modes[key] = set(names)
        self._stream.log(
            paths.controller(key),
            rr.StateConfiguration(values=names, colors=[colors.controller_color(m) for m in names]),
            static=True,
        )

    def _send_map_tracks(
        self,
        key: str,
        history: dict[str, list[Any]],
        color: colors.RGBA | None,
        ends: list[int],
        steps: np.ndarray,
        sim_times: np.ndarray,
    ) -> None:
        """One map-track row per entry of `ends`: the first `end` positions, one strip per controller run."""
        lat_lon = np.column_stack([history["lat_deg"], history["lon_deg"]])
        modes = np.asarray(history["mode"])
        strips, strip_colors, per_row = [], [], []
        for upto in ends:
            # Strips share their joining point, so the line is unbroken where the controller changes.
            breaks = np.r_[0, np.flatnonzero(modes[1:upto] != modes[: upto - 1]) + 1, upto]
            for a, b in itertools.pairwise(breaks):
                end = min(b + 1, upto)
                strips.append(lat_lon[a:end])
                strip_colors.append(color if color is not None else colors.controller_color(str(modes[a])))
            per_row.append(len(breaks) - 1)
        self._stream.send_columns(
            paths.map_track(key),
            self._times(steps, sim_times),
            fast.geo_line_strings(
                strips, np.array(strip_colors, dtype=np.uint8), rr.Radius.ui_points(2.5), per_row
            ),
        )

    def _log_final_track(self, key: str, color: colors.RGBA | None, step: int, sim_time_s: float) -> None:
        if self._forward("_log_final_track", key, color, step, sim_time_s):
            return
        history = self._histories.pop(key)
        self._send_map_tracks(
            key, history, color, [len(history["lat_deg"])], np.array([step]), np.array([sim_time_s])
        )

    def _send_series(self, entity: str, step: np.ndarray, sim_time_s: np.ndarray, values: np.ndarray) -> None:
        """One scalar per decision on `entity`."""
        if not self._forward("_send_series", entity, step, sim_time_s, values):
            self._stream.send_columns(entity, self._times(step, sim_time_s), fast.scalars(values))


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
