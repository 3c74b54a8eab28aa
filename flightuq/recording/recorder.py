"""Rerun recorders: the one place in flightuq that logs to Rerun.

Each recorder owns one explicit `rr.RecordingStream` (never the global `rr.init` stream) with an explicit
recording id, and sends to a `.rrd` file, a running viewer (`connect`), a viewer it spawns, or several of
these at once. The default layout (blueprint) is stored with the data, so a file opens laid out.

Files are written atomically: data goes to `<name>.partial.rrd` next to the target and is renamed to
`<name>.rrd` once complete (footer written). Closing happens on normal exit of the `with` block, on an
exception and on Ctrl-C (KeyboardInterrupt), and at interpreter exit for recorders never closed. A
process killed outright (SIGKILL, power loss) leaves the `.partial.rrd`, which Rerun and
`readback.Recording` read as it is and `readback.repair` completes.

Per-decision values are buffered and sent in columns (`send_columns`); rare events (switches, outcomes)
are logged as they happen.
"""

from __future__ import annotations

import atexit
import itertools
import json
import os
import socket
import sys
import weakref
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Self
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flightuq.errors import ConfigError
from flightuq.recording import colors, paths
from flightuq.recording.blueprint import flight_blueprint, training_blueprint
from flightuq.recording.geometry import LocalFrame, geodesic_circle, geodesic_distance_m
from flightuq.recording.trace import OPTIONAL_SERIES, EpisodeTrace, SwitchEvent
from flightuq.scenario import Scenario

DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
_OPEN_RECORDERS: weakref.WeakSet[_Recorder] = weakref.WeakSet()


def partial_path(path: Path) -> Path:
    """Where a recording is written until it is complete."""
    return path.with_name(path.stem + ".partial" + (path.suffix or ".rrd"))


def check_connect_url(url: str) -> str:
    """A viewer URL as `rr.GrpcSink` takes it; a bare host:port or port is completed. Raises ConfigError."""
    url = url.strip()
    if url.isdigit():
        url = f"127.0.0.1:{url}"
    if "://" not in url:
        url = f"rerun+http://{url}/proxy"
    if not url.startswith(_URL_SCHEMES) or not url.rstrip("/").endswith("/proxy"):
        raise ConfigError(
            f"--rerun-connect: '{url}' is not a Rerun viewer URL; allowed: rerun+http://HOST:PORT/proxy "
            f"(also rerun:// or rerun+https://), HOST:PORT or PORT (default {DEFAULT_CONNECT_URL})"
        )
    return url


def _values(**values: Any) -> rr.AnyValues:
    """Extra components for a row; one-element lists convert ~7x faster than bare scalars in rerun 0.41."""
    return rr.AnyValues(**{k: [v] for k, v in values.items()})


def _not_listening(url: str) -> str | None:
    """Why nothing accepts connections at a viewer URL, or None when something does."""
    address = urlsplit(url.replace("rerun://", "rerun+https://", 1))
    port = address.port or (443 if address.scheme.endswith("https") else 80)
    try:
        socket.create_connection((address.hostname or "127.0.0.1", port), timeout=2.0).close()
    except OSError as e:
        return e.strerror or str(e)
    return None


class _Recorder:
    """Owns the stream and its sinks; subclasses add content. Use as a context manager or call close()."""

    def __init__(self, path: str | Path | None, *, recording_id: str, application_id: str,
                 blueprint: rrb.Blueprint, connect: str | None, spawn: bool, spawn_port: int) -> None:
        if path is None and connect is None and not spawn:
            raise ValueError("a recorder needs a file path, a viewer to connect to, or spawn=True")
        self.path = Path(path) if path is not None else None
        self.recording_id = recording_id
        self._stream = rr.RecordingStream(application_id, recording_id=recording_id)
        # Wall-clock timelines would make two runs with the same seed differ; we log on our own timelines.
        self._stream.set_log_time_enabled(False)
        self._stream.set_log_tick_enabled(False)
        sinks: list[Any] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(partial_path(self.path))))
        if spawn:
            url = f"rerun+http://127.0.0.1:{spawn_port}/proxy"
            try:
                self._stream.spawn(port=spawn_port, connect=False)
                failed = _not_listening(url)
            except Exception as e:  # the viewer binary is missing
                failed = str(e)
            if failed:
                raise ConfigError(f"--rerun-spawn: the Rerun viewer did not start on port {spawn_port} "
                                  f"({failed}; no display?); use --rerun-connect URL or open the .rrd later")
            sinks.append(rr.GrpcSink(url))
        if connect is not None:
            url = check_connect_url(connect)
            if (failed := _not_listening(url)) is not None:
                raise ConfigError(f"--rerun-connect: no Rerun viewer at {url} ({failed}); start one with "
                                  "`rerun` first, or use --rerun-spawn")
            sinks.append(rr.GrpcSink(url))
        self._stream.set_sinks(*sinks, default_blueprint=blueprint)
        self.streaming = connect is not None or spawn
        self._pid = os.getpid()
        self._closed = False
        _OPEN_RECORDERS.add(self)

    # -- lifecycle -------------------------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(interrupted_by=exc)

    def flush(self) -> None:
        """Send everything buffered and wait until the sinks have it (the file is readable up to here)."""
        self._flush_buffers()
        self._stream.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        """Flush, write the file's footer and move it to its final name. Safe to call twice."""
        if self._closed or os.getpid() != self._pid:  # a forked worker must not finish the parent's file
            return
        self._closed = True
        try:
            self._flush_buffers()
            if interrupted_by is not None:
                self._stream.log(f"{paths.EVENTS}/run", rr.TextLog(
                    f"run interrupted: {type(interrupted_by).__name__}: {interrupted_by}", level="WARN"),
                    static=True)
            try:
                self._stream.flush()
            except RuntimeError as e:  # the live viewer went away; the file sink is still complete
                print(f"flightuq: live Rerun stream lost ({e}); the file is still written", file=sys.stderr)
        finally:
            self._stream.disconnect()  # drops the file sink, which writes the footer
            if self.path is not None and partial_path(self.path).exists():
                partial_path(self.path).replace(self.path)
            _OPEN_RECORDERS.discard(self)

    def _flush_buffers(self) -> None:
        """Subclasses send buffered columns here."""

    # -- shared content --------------------------------------------------------------------------------

    def _times(self, step: np.ndarray | None = None, sim_time_s: np.ndarray | None = None,
               train_step: np.ndarray | None = None) -> list[rr.TimeColumn]:
        out = []
        if step is not None:
            out.append(rr.TimeColumn("step", sequence=np.asarray(step, dtype=np.int64)))
        if sim_time_s is not None:
            out.append(rr.TimeColumn("sim_time", duration=np.asarray(sim_time_s, dtype=np.float64)))
        if train_step is not None:
            out.append(rr.TimeColumn("train_step", sequence=np.asarray(train_step, dtype=np.int64)))
        return out

    def _set_time(self, *, step: int | None = None, sim_time_s: float | None = None,
                  train_step: int | None = None) -> None:
        self._stream.reset_time()
        if step is not None:
            self._stream.set_time("step", sequence=int(step))
        if sim_time_s is not None:
            self._stream.set_time("sim_time", duration=float(sim_time_s))
        if train_step is not None:
            self._stream.set_time("train_step", sequence=int(train_step))

    def _log_scene(self, scenario: Scenario) -> LocalFrame:
        """Static scene: detectors with range rings, goal line and start, on the map and in local metres."""
        start_lat = float(np.mean(scenario.start.lat_deg))
        start_lon = float(np.mean(scenario.start.lon_deg))
        frame = LocalFrame(start_lat, start_lon)
        log = self._stream.log
        self._stream.send_property("local_frame", rr.AnyValues(ref_lat_deg=start_lat, ref_lon_deg=start_lon))
        self._stream.send_property("scenario", rr.AnyValues(name=scenario.name,
                                                            resolved=json.dumps(scenario.to_dict())))
        # Rerun's 2D views draw +y downwards; flipping y here keeps the data in (east, north) with north up.
        log(paths.LOCAL_ENU, rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)

        det_lat = np.array([d.lat_deg for d in scenario.detectors])
        det_lon = np.array([d.lon_deg for d in scenario.detectors])
        labels = [f"detector {i} (range {d.range_m / 1000:g} km)" for i, d in enumerate(scenario.detectors)]
        log(f"{paths.MAP}/detectors", rr.GeoPoints(lat_lon=np.c_[det_lat, det_lon],
                                                   radii=rr.Radius.ui_points(8.0),
                                                   colors=colors.DETECTOR_COLOR), static=True)
        log(f"{paths.LOCAL_ENU}/detectors", rr.Points2D(frame.to_local(det_lat, det_lon), labels=labels,
                                                         radii=rr.Radius.ui_points(8.0),
                                                         colors=colors.DETECTOR_COLOR), static=True)
        # Rings where p_d = exp(-(d / range)^2) is 37 % (d = range) and 1.8 % (d = 2 range).
        rings, ring_colors = [], []
        for d in scenario.detectors:
            for k, color in zip((1.0, 2.0), colors.RANGE_RING_COLORS, strict=True):
                rings.append(geodesic_circle(d.lat_deg, d.lon_deg, k * d.range_m))
                ring_colors.append(color)
        log(f"{paths.MAP}/detectors/rings", rr.GeoLineStrings(lat_lon=rings, colors=ring_colors,
                                                              radii=rr.Radius.ui_points(1.5)), static=True)
        log(f"{paths.LOCAL_ENU}/detectors/rings",
            rr.LineStrips2D([frame.to_local(r[:, 0], r[:, 1]) for r in rings], colors=ring_colors,
                            radii=rr.Radius.ui_points(1.5)), static=True)

        goal = self._goal_line(scenario, det_lat, det_lon)
        log(f"{paths.MAP}/goal", rr.GeoLineStrings(lat_lon=[goal], colors=colors.GOAL_COLOR,
                                                   radii=rr.Radius.ui_points(3.0)), static=True)
        log(f"{paths.LOCAL_ENU}/goal", rr.LineStrips2D([frame.to_local(goal[:, 0], goal[:, 1])],
                                                        colors=colors.GOAL_COLOR, labels=["goal"],
                                                        radii=rr.Radius.ui_points(3.0)), static=True)
        log(f"{paths.MAP}/start", rr.GeoPoints(lat_lon=[[start_lat, start_lon]], colors=colors.START_COLOR,
                                               radii=rr.Radius.ui_points(6.0)), static=True)
        log(f"{paths.LOCAL_ENU}/start", rr.Points2D([[0.0, 0.0]], colors=colors.START_COLOR, labels=["start"],
                                                     radii=rr.Radius.ui_points(6.0)), static=True)
        return frame

    @staticmethod
    def _goal_line(scenario: Scenario, det_lat: np.ndarray, det_lon: np.ndarray) -> np.ndarray:
        """(n, 2) lat/lon samples along the goal line, spanning the scene with a 1 deg margin."""
        lats = np.r_[det_lat, scenario.start.lat_deg]
        lons = np.r_[det_lon, scenario.start.lon_deg]
        if scenario.goal.line == "meridian":
            along = np.linspace(lats.min() - 1.0, lats.max() + 1.0, 50)
            return np.c_[along, np.full_like(along, scenario.goal.at_deg)]
        along = np.linspace(min(lons.min(), scenario.goal.at_deg) - 1.0, lons.max() + 1.0, 50)
        return np.c_[np.full_like(along, scenario.goal.at_deg), along]

    def _log_field(self, name: str, lat_grid: np.ndarray, lon_grid: np.ndarray, values: np.ndarray,
                   value_range: tuple[float, float] | None, **time: Any) -> np.ndarray:
        lat = np.asarray(lat_grid, dtype=np.float64)
        lon = np.asarray(lon_grid, dtype=np.float64)
        vals = np.asarray(values, dtype=np.float64)
        if lat.ndim != 1 or lon.ndim != 1 or vals.shape != (len(lat), len(lon)):
            raise ValueError(f"field '{name}': values must have shape (len(lat_grid), len(lon_grid)) = "
                             f"({len(lat)}, {len(lon)}) for 1-D grids, got {vals.shape}")
        # An image's row 0 is drawn at the top: rows run north to south, columns west to east.
        rows = np.argsort(-lat, kind="stable")
        cols = np.argsort(lon, kind="stable")
        image = vals[rows][:, cols]
        finite = image[np.isfinite(image)]
        lo, hi = value_range if value_range is not None else (
            (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
        self._set_time(**time)
        self._stream.log(paths.field_image(name),
                         rr.DepthImage(image.astype(np.float32), colormap=colors.FIELD_COLORMAP,
                                       depth_range=(lo, hi)),
                         rr.AnyValues(north_lat_deg=float(lat.max()), south_lat_deg=float(lat.min()),
                                      west_lon_deg=float(lon.min()), east_lon_deg=float(lon.max())))
        grid_lat, grid_lon = np.meshgrid(lat[rows], lon[cols], indexing="ij")
        self._stream.log(paths.field_points(name),
                         rr.GeoPoints(lat_lon=np.c_[grid_lat.ravel(), grid_lon.ravel()],
                                      colors=colors.colormap(image.ravel(), (lo, hi)),
                                      radii=rr.Radius.ui_points(4.0)))
        return image


class _EpisodeBuffer:
    """Per-decision rows of one episode, sent in columns every `flush_every` steps and at the end."""

    def __init__(self, recorder: FlightRecorder, key: str, color: colors.RGBA | None, flush_every: int,
                 auto_switch_events: bool) -> None:
        self._recorder = recorder
        self.key = key
        self._color = color
        self._flush_every = flush_every
        self._auto_switch_events = auto_switch_events
        self._rows: list[dict[str, Any]] = []
        self._sent = 0
        self._history: dict[str, list[Any]] = {"lat_deg": [], "lon_deg": [], "mode": []}
        self._last: dict[str, Any] | None = None
        self.finished = False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self.finished:
            self.finish("interrupted" if exc is not None else None)

    def add_step(self, *, step: int, sim_time_s: float, lat_deg: float, lon_deg: float, heading_deg: float,
                 altitude_m: float, airspeed_mps: float, p_d: float, reward: float, mode: str,
                 u_e: float | None = None, u_a: float | None = None, u_e_norm: float | None = None,
                 u_a_norm: float | None = None, threshold: float | None = None) -> None:
        """One decision; see `EpisodeTrace` for the meaning of each value."""
        row = dict(step=step, sim_time_s=sim_time_s, lat_deg=lat_deg, lon_deg=lon_deg,
                   heading_deg=heading_deg, altitude_m=altitude_m, airspeed_mps=airspeed_mps, p_d=p_d,
                   reward=reward, mode=mode, u_e=u_e, u_a=u_a, u_e_norm=u_e_norm, u_a_norm=u_a_norm,
                   threshold=threshold)
        if self._auto_switch_events and self._last is not None and self._last["mode"] != mode:
            values = {k: float(row[k]) for k in OPTIONAL_SERIES if row[k] is not None}
            self.log_switch(SwitchEvent(step, sim_time_s, self._last["mode"], mode, values))
        self._rows.append(row)
        self._last = row
        if len(self._rows) >= self._flush_every:
            self.flush()

    def log_switch(self, event: SwitchEvent) -> None:
        self._recorder.log_switch(self.key, event)

    def flush(self) -> None:
        if not self._rows:
            return
        trace = EpisodeTrace.from_rows(self._rows)
        self._rows = []
        self._recorder._send_steps(self.key, trace, self._history, self._color, first=self._sent == 0)
        self._sent += len(trace)

    def finish(self, outcome: str | None) -> None:
        """Send what is buffered, the final track and the outcome."""
        self.flush()
        self.finished = True
        if self._last is not None:
            self._recorder._log_final_track(self.key, self._history, self._color, self._last)
            if outcome is not None:
                self._recorder.log_outcome(self.key, outcome, step=self._last["step"],
                                           sim_time_s=self._last["sim_time_s"])
        self._recorder._open_episodes.discard(self)


class FlightRecorder(_Recorder):
    """Recording of flown episodes (fly, demo, evaluate, deployment): scene, tracks, series, switches.

    `path` is the `.rrd` to write (None: stream only); `connect` a viewer URL to stream to (see
    `check_connect_url`); `spawn` starts a viewer and streams to it. Timelines: `step` (decision index
    within the episode) and `sim_time` (simulated time, a duration).
    """

    def __init__(self, path: str | Path | None, *, recording_id: str, scenario: Scenario,
                 application_id: str = "flightuq", connect: str | None = None, spawn: bool = False,
                 spawn_port: int = 9876, map_track_every: int = 25) -> None:
        super().__init__(path, recording_id=recording_id, application_id=application_id,
                         blueprint=self._blueprint(), connect=connect, spawn=spawn, spawn_port=spawn_port)
        self.scenario = scenario
        self.frame = self._log_scene(scenario)
        self._map_track_every = max(1, int(map_track_every))
        self._open_episodes: set[_EpisodeBuffer] = set()
        self._lane_modes: dict[str, set[str]] = {}

    @staticmethod
    def _blueprint() -> rrb.Blueprint:
        return flight_blueprint()

    # -- episodes --------------------------------------------------------------------------------------

    def log_episode(self, episode_index: int, trace: EpisodeTrace, *, label: str | None = None,
                    color: colors.RGBA | None = None) -> str:
        """A finished episode in one go; returns its episode key. `color` replaces controller colours."""
        key = paths.episode_key(episode_index, label)
        history: dict[str, list[Any]] = {"lat_deg": [], "lon_deg": [], "mode": []}
        self._send_steps(key, trace, history, color, first=True)
        for event in trace.switch_events():
            self.log_switch(key, event)
        if len(trace):
            last = {"step": int(trace.step[-1]), "sim_time_s": float(trace.sim_time_s[-1])}
            self._log_final_track(key, history, color, last)
            if trace.outcome is not None:
                self.log_outcome(key, trace.outcome, step=last["step"], sim_time_s=last["sim_time_s"])
        return key

    def episode(self, episode_index: int, *, label: str | None = None, color: colors.RGBA | None = None,
                flush_every: int | None = None, auto_switch_events: bool = True) -> _EpisodeBuffer:
        """A buffered episode: call `add_step(...)` per decision, then `finish(outcome)` (or use `with`).

        Rows are sent in columns every `flush_every` steps (default: 25 when streaming to a viewer, so it
        follows along; 1000 when only writing a file, where fewer, larger sends cost less). With
        `auto_switch_events`, a change of `mode` between steps logs a switch event with that step's
        uncertainties; otherwise call `log_switch` yourself.
        """
        if flush_every is None:
            flush_every = 25 if self.streaming else 1000
        buffer = _EpisodeBuffer(self, paths.episode_key(episode_index, label), color, max(1, flush_every),
                                auto_switch_events)
        self._open_episodes.add(buffer)
        return buffer

    def log_switch(self, key: str | int, event: SwitchEvent) -> None:
        """A controller switch as a TextLog, its values attached as components (for readback)."""
        key = paths.episode_key(key) if isinstance(key, int) else key
        self._set_time(step=event.step, sim_time_s=event.sim_time_s)
        self._stream.log(paths.events(key),
                         rr.TextLog(f"switch {event.describe()}", level="INFO"),
                         _values(event="switch", from_mode=event.from_mode, to_mode=event.to_mode,
                                 **{k: float(v) for k, v in event.values.items()}))

    def log_outcome(self, key: str | int, outcome: str, *, step: int, sim_time_s: float) -> None:
        key = paths.episode_key(key) if isinstance(key, int) else key
        level = "INFO" if outcome == "success" else "WARN"
        self._set_time(step=step, sim_time_s=sim_time_s)
        self._stream.log(paths.events(key), rr.TextLog(f"outcome: {outcome} at step {step}", level=level),
                         _values(event="outcome", outcome=outcome))

    def log_event(self, key: str | int, text: str, *, step: int, sim_time_s: float,
                  level: str = "INFO") -> None:
        """Any other rare event of an episode (a failure message, a note from deployment)."""
        key = paths.episode_key(key) if isinstance(key, int) else key
        self._set_time(step=step, sim_time_s=sim_time_s)
        self._stream.log(paths.events(key), rr.TextLog(text, level=level), _values(event="note"))

    def log_field(self, name: str, lat_grid: np.ndarray, lon_grid: np.ndarray, values: np.ndarray, *,
                  step: int | None = None, sim_time_s: float | None = None,
                  value_range: tuple[float, float] | None = None) -> np.ndarray:
        """An uncertainty field: `values[i, j]` at (`lat_grid[i]`, `lon_grid[j]`), as a colour-mapped image
        (north up, west left) and as coloured points on the map. Returns the image array as logged."""
        return self._log_field(name, lat_grid, lon_grid, values, value_range, step=step,
                               sim_time_s=sim_time_s)

    def _flush_buffers(self) -> None:
        for buffer in list(self._open_episodes):
            buffer.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        if not self._closed:
            for buffer in list(self._open_episodes):
                buffer.finish("interrupted" if interrupted_by is not None else None)
        super().close(interrupted_by=interrupted_by)

    # -- columns ---------------------------------------------------------------------------------------

    def _send_steps(self, key: str, trace: EpisodeTrace, history: dict[str, list[Any]],
                    color: colors.RGBA | None, *, first: bool) -> None:
        """Send a block of consecutive decisions; `history` holds the episode's earlier positions/modes."""
        n = len(trace)
        if n == 0:
            return
        send = self._stream.send_columns
        times = self._times(trace.step, trace.sim_time_s)
        lat_lon = np.c_[trace.lat_deg, trace.lon_deg]
        local = self.frame.to_local(trace.lat_deg, trace.lon_deg)
        point_colors = (np.tile(np.array(color, dtype=np.uint8), (n, 1)) if color is not None
                        else colors.controller_colors(trace.mode))
        send(paths.map_aircraft(key), times, rr.GeoPoints.columns(positions=lat_lon, colors=point_colors))
        send(paths.local_aircraft(key), times, rr.Points2D.columns(positions=local, colors=point_colors))

        # Track segment i joins decision i-1 to i and is coloured by who flew it (the controller at i-1).
        prev_lat = history["lat_deg"][-1] if history["lat_deg"] else None
        all_local = local if prev_lat is None else np.r_[
            self.frame.to_local(np.array([prev_lat]), np.array([history["lon_deg"][-1]])), local]
        all_modes = trace.mode if prev_lat is None else np.r_[np.array([history["mode"][-1]]), trace.mode]
        if len(all_local) > 1:
            segments = np.stack([all_local[:-1], all_local[1:]], axis=1)
            seg_colors = (np.tile(np.array(color, dtype=np.uint8), (len(segments), 1)) if color is not None
                          else colors.controller_colors(all_modes[:-1]))
            offset = 0 if prev_lat is not None else 1
            seg_times = self._times(trace.step[offset:], trace.sim_time_s[offset:])
            send(paths.local_track(key), seg_times,
                 rr.LineStrips2D.columns(strips=segments, colors=seg_colors))

        for attr, quantity in paths.FLIGHT_SERIES.items():
            values = getattr(trace, attr)
            if values is not None:
                if first:
                    self._stream.log(paths.series(quantity, key), rr.SeriesLines(
                        colors=colors.SERIES_COLORS[quantity], names=f"{quantity} {key}"), static=True)
                send(paths.series(quantity, key), times, rr.Scalars.columns(scalars=values))

        # Controller state: one row where the mode changes (and at the episode's first decision).
        prev_mode = history["mode"][-1] if history["mode"] else None
        changed = np.r_[trace.mode[0] != prev_mode, trace.mode[1:] != trace.mode[:-1]]
        if first or prev_mode is None:
            changed[0] = True
        if changed.any():
            self._configure_controller_lane(key, set(trace.mode.tolist()))
            idx = np.flatnonzero(changed)
            send(paths.controller(key), self._times(trace.step[idx], trace.sim_time_s[idx]),
                 rr.StateChange.columns(state=trace.mode[idx].tolist()))

        # The map view shows only the latest row of an entity, so the track there is the whole flight
        # so far, re-sent every `map_track_every` decisions (a few dozen rows per episode).
        start = len(history["lat_deg"])
        history["lat_deg"].extend(trace.lat_deg.tolist())
        history["lon_deg"].extend(trace.lon_deg.tolist())
        history["mode"].extend(trace.mode.tolist())
        rows = [i for i in range(n) if (start + i) % self._map_track_every == 0 and start + i > 0]
        if rows:
            self._send_map_tracks(key, history, color, [start + i + 1 for i in rows],
                                  trace.step[rows], trace.sim_time_s[rows])

    def _configure_controller_lane(self, key: str, modes: set[str]) -> None:
        """Static colours for the episode's state lane; re-sent only when a new controller name appears."""
        known = self._lane_modes.get(key)
        if known is not None and modes <= known:
            return
        names = sorted(set(colors.CONTROLLER_COLORS) | (known or set()) | modes)
        self._lane_modes[key] = set(names)
        self._stream.log(paths.controller(key), rr.StateConfiguration(
            values=names, colors=[colors.controller_color(m) for m in names]), static=True)

    def _send_map_tracks(self, key: str, history: dict[str, list[Any]], color: colors.RGBA | None,
                         ends: list[int], steps: np.ndarray, sim_times: np.ndarray) -> None:
        """One map-track row per entry of `ends`: the first `end` positions, one strip per controller run."""
        lat = np.asarray(history["lat_deg"])
        lon = np.asarray(history["lon_deg"])
        modes = np.asarray(history["mode"])
        strips, strip_colors, per_row = [], [], []
        for upto in ends:
            # Strips share their joining point, so the line is unbroken where the controller changes.
            breaks = np.r_[0, np.flatnonzero(modes[1:upto] != modes[:upto - 1]) + 1, upto]
            for a, b in itertools.pairwise(breaks):
                end = min(b + 1, upto)
                strips.append(np.column_stack([lat[a:end], lon[a:end]]))
                strip_colors.append(color if color is not None else colors.controller_color(str(modes[a])))
            per_row.append(len(breaks) - 1)
        columns = rr.GeoLineStrings.columns(line_strings=strips, colors=strip_colors,
                                            radii=np.full(len(strips), rr.Radius.ui_points(2.5)))
        self._stream.send_columns(paths.map_track(key), self._times(steps, sim_times),
                                  columns.partition(per_row))

    def _log_final_track(self, key: str, history: dict[str, list[Any]], color: colors.RGBA | None,
                         last: dict[str, Any]) -> None:
        self._send_map_tracks(key, history, color, [len(history["lat_deg"])], np.array([last["step"]]),
                              np.array([last["sim_time_s"]]))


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
            self.log_episode(episode_index, traces[name], label=name,
                             color=colors.BACKEND_COLORS[i % len(colors.BACKEND_COLORS)])
        ref = traces[names[0]]
        out = {}
        for name in names[1:]:
            other = traces[name]
            n = min(len(ref), len(other))
            dist = geodesic_distance_m(ref.lat_deg[:n], ref.lon_deg[:n], other.lat_deg[:n], other.lon_deg[:n])
            entity = f"{paths.DIVERGENCE}/{name}_vs_{names[0]}/{paths.episode_key(episode_index)}"
            self._stream.send_columns(entity, self._times(ref.step[:n], ref.sim_time_s[:n]),
                                      rr.Scalars.columns(scalars=dist))
            out[name] = dist
        return out


class TrainingRecorder(_Recorder):
    """Training metrics against the `train_step` timeline, plus field snapshots at their steps.

    Metrics are grouped into views by name (see `paths.TRAIN_GROUPS`: u_e, u_a, lambda_e; names containing
    "loss"; alpha; success_rate; steps_per_s; anything else under "other"). They are buffered and sent in
    columns every `flush_every` calls of `log_metrics` and on close.
    """

    def __init__(self, path: str | Path | None, *, recording_id: str, scenario: Scenario | None = None,
                 application_id: str = "flightuq", connect: str | None = None, spawn: bool = False,
                 spawn_port: int = 9876, flush_every: int = 100) -> None:
        super().__init__(path, recording_id=recording_id, application_id=application_id,
                         blueprint=training_blueprint(), connect=connect, spawn=spawn, spawn_port=spawn_port)
        self.frame = self._log_scene(scenario) if scenario is not None else None
        self._flush_every = max(1, int(flush_every))
        self._pending: dict[str, tuple[list[int], list[float]]] = {}
        self._calls = 0

    def log_metrics(self, train_step: int, metrics: Mapping[str, float | None] | None = None,
                    **more: float | None) -> None:
        """Metric values at one training step; None values are left out (a metric not measured then)."""
        for name, value in {**(metrics or {}), **more}.items():
            if value is None:
                continue
            steps, values = self._pending.setdefault(name, ([], []))
            steps.append(int(train_step))
            values.append(float(value))
        self._calls += 1
        if self._calls % self._flush_every == 0:
            self._flush_buffers()

    def log_field(self, name: str, lat_grid: np.ndarray, lon_grid: np.ndarray, values: np.ndarray, *,
                  train_step: int, value_range: tuple[float, float] | None = None) -> np.ndarray:
        """A field snapshot at `train_step`; see `FlightRecorder.log_field`."""
        return self._log_field(name, lat_grid, lon_grid, values, value_range, train_step=train_step)

    def log_event(self, text: str, *, train_step: int, level: str = "INFO") -> None:
        self._set_time(train_step=train_step)
        self._stream.log(f"{paths.EVENTS}/train", rr.TextLog(text, level=level))

    def _flush_buffers(self) -> None:
        pending, self._pending = self._pending, {}
        for name, (steps, values) in pending.items():
            self._stream.send_columns(paths.train_metric(name), self._times(train_step=np.array(steps)),
                                      rr.Scalars.columns(scalars=np.array(values)))


@atexit.register
def _close_open_recorders() -> None:
    """Recorders never closed (no `with`, Ctrl-C outside one) still get complete files at exit."""
    for recorder in list(_OPEN_RECORDERS):
        recorder.close()
