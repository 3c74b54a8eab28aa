"""What every Rerun recorder shares: the stream, its sinks, atomic files, the scene and fields.

The `flightuq.recording` package is the one place in flightuq that logs to Rerun (`flight` and
`training` hold the recorders built on this base).

Each recorder owns one explicit `rr.RecordingStream` (never the global `rr.init` stream) with an explicit
recording id, and sends to a `.rrd` file, a running viewer (`connect`), a viewer it spawns, or several of
these at once. The default layout (blueprint) is stored with the data, so a file opens laid out.

Files are written atomically: data goes to `<name>.partial.rrd` next to the target and is renamed to
`<name>.rrd` once complete (footer written). Closing happens on normal exit of the `with` block, on an
exception and on Ctrl-C (KeyboardInterrupt), and at interpreter exit for recorders never closed. A
process killed outright (SIGKILL, power loss) while it holds the stream leaves the `.partial.rrd`,
which Rerun and `readback.Recording` read as it is and `readback.repair` completes; with an offloaded
recorder that is the child process, and a killed parent leaves a complete file.

Per-decision values are buffered and sent in columns, every entity of a block of decisions in one
record batch (`columns.RowBatch`); rare events (switches, outcomes) go with the block they happened in
or are sent as they happen. A flight recorder does its logging in a child process when a core is free for
it (`default_offload`; `offload=True` forces it, see `offload`), so an episode loop waits for almost none
of it; a SIGKILLed parent then still leaves a complete file. A live viewer is started and checked in the
caller's process either way, so its errors reach the constructor.
"""

from __future__ import annotations

import atexit
import json
import os
import socket
import sys
import weakref
from pathlib import Path
from types import TracebackType
from typing import Any, Self
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from flightuq.errors import ConfigError
from flightuq.recording import colors, paths
from flightuq.recording import columns as fast
from flightuq.recording.geometry import LocalFrame, geodesic_circle
from flightuq.recording.offload import START_METHOD, Interruption, RecorderProcess, describe
from flightuq.scenario import Scenario

DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
_URL_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
_OPEN_RECORDERS: weakref.WeakSet[RecorderBase] = weakref.WeakSet()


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


def live_viewers(connect: str | None, spawn: bool, spawn_port: int) -> list[str]:
    """The URLs of the live viewers to stream to: the one spawned (started here) and the one to connect to.

    Raises ConfigError, naming the option, when the viewer does not start or nothing listens at the URL."""
    urls = []
    if spawn:
        url = f"rerun+http://127.0.0.1:{spawn_port}/proxy"
        try:
            rr.spawn(
                port=spawn_port,
                connect=False,
                executable_path=_viewer_beside_python(),
                # The SDK spawns only for an enabled stream; this one starts the viewer and is dropped.
                recording=rr.RecordingStream("flightuq-viewer-launcher"),
            )
            failed = _not_listening(url)
        except Exception as e:  # the viewer binary is missing
            # The SDK's message goes on for lines with install advice: its first line says what failed.
            failed = (str(e).strip().splitlines() or [type(e).__name__])[0]
        if failed:
            raise ConfigError(
                f"--rerun-spawn: the Rerun viewer did not start on port {spawn_port} "
                f"({failed}; no display?); use --rerun-connect URL or open the .rrd later"
            )
        urls.append(url)
    if connect is not None and (url := check_connect_url(connect)) not in urls:
        if (failed := _not_listening(url)) is not None:
            raise ConfigError(
                f"--rerun-connect: no Rerun viewer at {url} ({failed}); start one with "
                "`rerun` first, or use --rerun-spawn"
            )
        urls.append(url)
    return urls


def _viewer_beside_python() -> str | None:
    """The `rerun` viewer that rerun-sdk installed next to this Python (a virtualenv's bin/, which need
    not be on PATH), or None to let the SDK search PATH."""
    viewer = Path(sys.executable).with_name("rerun.exe" if os.name == "nt" else "rerun")
    return str(viewer) if viewer.is_file() else None


def _not_listening(url: str) -> str | None:
    """Why nothing accepts connections at a viewer URL, or None when something does."""
    address = urlsplit(url.replace("rerun://", "rerun+https://", 1))
    port = address.port or (443 if address.scheme.endswith("https") else 80)
    try:
        socket.create_connection((address.hostname or "127.0.0.1", port), timeout=2.0).close()
    except OSError as e:
        return e.strerror or str(e)
    return None


# FLIGHTUQ_RECORDER_PROCESS=auto|on|off chooses where flight recorders log when the caller does not
# say (`offload=None`). "auto" (the default) offloads when a core is free for the child: with one, the
# kinematic episode loop paid ~4 % per episode instead of ~13 % in-process (tools/bench_recorder.py);
# without one, the child's work can only take the loop's cores (an earlier run got slower with it; the
# `--busy 2` run found no difference beyond the noise), so such runs stay in-process.
OFFLOAD_ENV = "FLIGHTUQ_RECORDER_PROCESS"
_OFFLOAD_CHOICES = {"auto": None, "on": True, "1": True, "off": False, "0": False}


def free_cores(cores: int, load_1min: float, own_busy: float) -> float:
    """Cores left idle by the other processes and by this one: the 1-minute load average less this
    process's own share of it (`own_busy`, its CPU time over its lifetime, at most 1 busy core), then
    less the core this process itself keeps busy."""
    others = max(0.0, load_1min - min(own_busy, 1.0))
    return cores - others - 1.0


def _core_free() -> bool:
    """A core is free for a recorder child right now (a forked one: a spawned child takes ~0.5 s to
    start, more than it saves in a short run)."""
    if START_METHOD != "fork" or not hasattr(os, "getloadavg"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    t = os.times()
    own_busy = (t.user + t.system) / max(t.elapsed - _STARTED_ELAPSED, 1e-3)
    return free_cores(cores, os.getloadavg()[0], own_busy) >= 0.5


_STARTED_ELAPSED = os.times().elapsed  # ~ when this process started, for its CPU share


def default_offload(connect: str | None, spawn: bool) -> bool:
    """Whether to offload when not told: as FLIGHTUQ_RECORDER_PROCESS says (see OFFLOAD_ENV), where
    `offload_possible`."""
    if not offload_possible(connect, spawn):
        return False
    value = os.environ.get(OFFLOAD_ENV, "auto").strip().lower()
    if value not in _OFFLOAD_CHOICES:
        raise ConfigError(
            f"environment variable {OFFLOAD_ENV}={value!r}: allowed values are auto, on, off (or 1, 0)"
        )
    choice = _OFFLOAD_CHOICES[value]
    return _core_free() if choice is None else choice


def offload_possible(connect: str | None, spawn: bool) -> bool:
    """A child streams to one live viewer at most: the one spawned, or the one to connect to."""
    return not (spawn and connect is not None)


def scene_frame(scenario: Scenario) -> LocalFrame:
    """The local east/north frame, centred on the start area."""
    return LocalFrame(float(np.mean(scenario.start.lat_deg)), float(np.mean(scenario.start.lon_deg)))


class RecorderBase:
    """Owns the stream and its sinks; subclasses add content. Use as a context manager or call close().

    With `remote` (the subclass's own constructor arguments), the stream lives in a child process that
    builds this recorder from them (`offload.RecorderProcess`); every method that touches the stream
    then forwards its call there instead (see `_forward`).
    """

    def __init__(
        self,
        path: str | Path | None,
        *,
        recording_id: str,
        application_id: str,
        blueprint: rrb.Blueprint | None,
        connect: str | None,
        spawn: bool,
        spawn_port: int,
        remote: dict[str, Any] | None = None,
    ) -> None:
        if path is None and connect is None and not spawn:
            raise ValueError("a recorder needs a file path, a viewer to connect to, or spawn=True")
        self.path = Path(path) if path is not None else None
        self.recording_id = recording_id
        self.streaming = connect is not None or spawn
        self._pid = os.getpid()
        self._closed = False
        self._remote: RecorderProcess | None = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        # The viewer is started and checked here, also for a child, so that its errors reach the caller.
        viewers = live_viewers(connect, spawn, spawn_port)
        if remote is not None:
            # The child connects to the viewer started here (at most one: see offload_possible).
            viewer = {"connect": viewers[0] if viewers else None, "spawn": False}
            self._remote = RecorderProcess(type(self), {**remote, **viewer, "offload": False})
            _OPEN_RECORDERS.add(self)
            return
        self._stream = rr.RecordingStream(application_id, recording_id=recording_id)
        # Wall-clock timelines would make two runs with the same seed differ; we log on our own timelines.
        self._stream.set_log_time_enabled(False)
        self._stream.set_log_tick_enabled(False)
        sinks: list[Any] = [rr.GrpcSink(url) for url in viewers]
        if self.path is not None:
            sinks.insert(0, rr.FileSink(str(partial_path(self.path))))
        self._stream.set_sinks(*sinks, default_blueprint=blueprint)
        _OPEN_RECORDERS.add(self)

    @property
    def recorder_pid(self) -> int | None:
        """The process id of the child doing the logging, or None when it is done in this process."""
        return self._remote.process.pid if self._remote is not None else None

    def _forward(self, name: str, *args: Any, **kwargs: Any) -> bool:
        """Send a call of method `name` to the recorder process; False (nothing sent) when in-process."""
        if self._remote is None:
            return False
        self._remote.call(name, *args, **kwargs)
        return True

    # -- lifecycle -------------------------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(interrupted_by=exc)

    def flush(self) -> None:
        """Send everything buffered and wait until the sinks have it (the file is readable up to here)."""
        self._flush_buffers()
        if self._remote is not None:
            self._remote.flush()
        else:
            self._stream.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        """Flush, write the file's footer and move it to its final name. Safe to call twice."""
        if self._closed or os.getpid() != self._pid:  # a forked worker must not finish the parent's file
            return
        self._closed = True
        if self._remote is not None:
            try:
                self._flush_buffers()
            finally:
                _OPEN_RECORDERS.discard(self)
                self._remote.close(describe(interrupted_by) if interrupted_by is not None else None)
            return
        try:
            self._flush_buffers()
            if interrupted_by is not None:
                why = (
                    str(interrupted_by)
                    if isinstance(interrupted_by, Interruption)
                    else describe(interrupted_by)
                )
                self._stream.log(
                    f"{paths.EVENTS}/run", rr.TextLog(f"run interrupted: {why}", level="WARN"), static=True
                )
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

    def _set_time(
        self, *, step: int | None = None, sim_time_s: float | None = None, train_step: int | None = None
    ) -> None:
        self._stream.reset_time()
        if step is not None:
            self._stream.set_time("step", sequence=int(step))
        if sim_time_s is not None:
            self._stream.set_time("sim_time", duration=float(sim_time_s))
        if train_step is not None:
            self._stream.set_time("train_step", sequence=int(train_step))

    def _log_scene(self, scenario: Scenario) -> LocalFrame:
        """Static scene: detectors with range rings, goal line and start, on the map and in local metres."""
        frame = scene_frame(scenario)
        self._stream.send_property(
            "local_frame", rr.AnyValues(ref_lat_deg=frame.ref_lat_deg, ref_lon_deg=frame.ref_lon_deg)
        )
        self._stream.send_property(
            "scenario", rr.AnyValues(name=scenario.name, resolved=json.dumps(scenario.to_dict()))
        )
        batch = fast.RowBatch(None)
        for entity, columns in _scene_rows(scenario, frame):
            batch.add(entity, columns)
        fast.send(self._stream, batch)
        return frame

    def _log_field(
        self,
        name: str,
        lat_grid: np.ndarray,
        lon_grid: np.ndarray,
        values: np.ndarray,
        value_range: tuple[float, float] | None,
        **time: Any,
    ) -> np.ndarray:
        lat = np.asarray(lat_grid, dtype=np.float64)
        lon = np.asarray(lon_grid, dtype=np.float64)
        vals = np.asarray(values, dtype=np.float64)
        if lat.ndim != 1 or lon.ndim != 1 or vals.shape != (len(lat), len(lon)):
            raise ValueError(
                f"field '{name}': values must have shape (len(lat_grid), len(lon_grid)) = "
                f"({len(lat)}, {len(lon)}) for 1-D grids, got {vals.shape}"
            )
        # An image's row 0 is drawn at the top: rows run north to south, columns west to east.
        rows = np.argsort(-lat, kind="stable")
        cols = np.argsort(lon, kind="stable")
        image = vals[rows][:, cols]
        finite = image[np.isfinite(image)]
        lo, hi = (
            value_range
            if value_range is not None
            else ((float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0))
        )
        if not hi > lo:  # a constant field still needs a non-empty colour range
            hi = lo + 1.0
        if self._forward(
            "_log_field", name, lat, lon, vals, value_range, **time
        ):  # checked here, drawn there
            return image
        self._set_time(**time)
        self._stream.log(
            paths.field_image(name),
            rr.DepthImage(image.astype(np.float32), colormap=colors.FIELD_COLORMAP, depth_range=(lo, hi)),
            rr.AnyValues(
                north_lat_deg=float(lat.max()),
                south_lat_deg=float(lat.min()),
                west_lon_deg=float(lon.min()),
                east_lon_deg=float(lon.max()),
            ),
        )
        grid_lat, grid_lon = np.meshgrid(lat[rows], lon[cols], indexing="ij")
        self._stream.log(
            paths.field_points(name),
            rr.GeoPoints(
                lat_lon=np.c_[grid_lat.ravel(), grid_lon.ravel()],
                colors=colors.colormap(image.ravel(), (lo, hi)),
                radii=rr.Radius.ui_points(4.0),
            ),
        )
        return image


def _goal_line(scenario: Scenario, det_lat: np.ndarray, det_lon: np.ndarray) -> np.ndarray:
    """(n, 2) lat/lon samples along the goal line, spanning the scene with a 1 deg margin."""
    lats = np.r_[det_lat, scenario.start.lat_deg]
    lons = np.r_[det_lon, scenario.start.lon_deg]
    if scenario.goal.line == "meridian":
        along = np.linspace(lats.min() - 1.0, lats.max() + 1.0, 50)
        return np.c_[along, np.full_like(along, scenario.goal.at_deg)]
    along = np.linspace(lons.min() - 1.0, lons.max() + 1.0, 50)
    return np.c_[np.full_like(along, scenario.goal.at_deg), along]


# The scene's static rows per scenario (its resolved JSON), converted by the SDK once per process.
_SCENES: dict[str, list[tuple[str, list[fast.Column]]]] = {}


def _scene_rows(scenario: Scenario, frame: LocalFrame) -> list[tuple[str, list[fast.Column]]]:
    key = json.dumps(scenario.to_dict(), sort_keys=True)
    if key not in _SCENES:
        _SCENES[key] = [(entity, fast.as_row(row)) for entity, row in _scene(scenario, frame)]
    return _SCENES[key]


def _scene(scenario: Scenario, frame: LocalFrame) -> list[tuple[str, Any]]:
    """(entity, archetype) of every static scene element."""
    start_lat, start_lon = frame.ref_lat_deg, frame.ref_lon_deg
    det_lat = np.array([d.lat_deg for d in scenario.detectors])
    det_lon = np.array([d.lon_deg for d in scenario.detectors])
    labels = [f"detector {i} (range {d.range_m / 1000:g} km)" for i, d in enumerate(scenario.detectors)]
    # Rings where p_d = exp(-(d / range)^2) is 37 % (d = range) and 1.8 % (d = 2 range).
    rings, ring_colors = [], []
    for d in scenario.detectors:
        for k, color in zip((1.0, 2.0), colors.RANGE_RING_COLORS, strict=True):
            rings.append(geodesic_circle(d.lat_deg, d.lon_deg, k * d.range_m))
            ring_colors.append(color)
    goal = _goal_line(scenario, det_lat, det_lon)
    return [
        # Rerun's 2D views draw +y downwards; flipping y keeps the data in (east, north) with north up.
        (paths.LOCAL_ENU, rr.Transform3D(scale=[1.0, -1.0, 1.0])),
        (
            f"{paths.MAP}/detectors",
            rr.GeoPoints(
                lat_lon=np.c_[det_lat, det_lon], radii=rr.Radius.ui_points(8.0), colors=colors.DETECTOR_COLOR
            ),
        ),
        (
            f"{paths.LOCAL_ENU}/detectors",
            rr.Points2D(
                frame.to_local(det_lat, det_lon),
                labels=labels,
                radii=rr.Radius.ui_points(8.0),
                colors=colors.DETECTOR_COLOR,
            ),
        ),
        (
            f"{paths.MAP}/detectors/rings",
            rr.GeoLineStrings(lat_lon=rings, colors=ring_colors, radii=rr.Radius.ui_points(1.5)),
        ),
        (
            f"{paths.LOCAL_ENU}/detectors/rings",
            rr.LineStrips2D(
                [frame.to_local(r[:, 0], r[:, 1]) for r in rings],
                colors=ring_colors,
                radii=rr.Radius.ui_points(1.5),
            ),
        ),
        (
            f"{paths.MAP}/goal",
            rr.GeoLineStrings(lat_lon=[goal], colors=colors.GOAL_COLOR, radii=rr.Radius.ui_points(3.0)),
        ),
        (
            f"{paths.LOCAL_ENU}/goal",
            rr.LineStrips2D(
                [frame.to_local(goal[:, 0], goal[:, 1])],
                colors=colors.GOAL_COLOR,
                labels=["goal"],
                radii=rr.Radius.ui_points(3.0),
            ),
        ),
        (
            f"{paths.MAP}/start",
            rr.GeoPoints(
                lat_lon=[[start_lat, start_lon]], colors=colors.START_COLOR, radii=rr.Radius.ui_points(6.0)
            ),
        ),
        (
            f"{paths.LOCAL_ENU}/start",
            rr.Points2D(
                [[0.0, 0.0]], colors=colors.START_COLOR, labels=["start"], radii=rr.Radius.ui_points(6.0)
            ),
        ),
    ]


@atexit.register
def _close_open_recorders() -> None:
    """Recorders never closed (no `with`, Ctrl-C outside one) still get complete files at exit."""
    for recorder in list(_OPEN_RECORDERS):
        recorder.close()
