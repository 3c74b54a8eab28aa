"""What every recorder shares: its writer (in this process or in a child), flushing and closing.

A recorder turns each call into a drawing (`content`) and hands it to its writer (`transport`), the only
thing that holds a stream, so a call draws the same in-process and in a child. Closing happens on normal
exit of the `with` block, on an exception and on Ctrl-C (KeyboardInterrupt), and at interpreter exit for
recorders never closed. A process killed outright while it holds the stream leaves the `.partial.rrd`
(`repair` completes it); with an offloaded recorder that is the child, and a killed parent leaves a
complete file.
"""

from __future__ import annotations

import atexit
import os
import weakref
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
import rerun.blueprint as rrb

from flightuq.recording.content.canvas import Canvas, Drawing
from flightuq.recording.content.field import Field
from flightuq.recording.transport.child import ChildWriter, describe
from flightuq.recording.transport.stream import StreamSpec, StreamWriter, Writer
from flightuq.recording.transport.viewers import live_viewers

_OPEN_RECORDERS: weakref.WeakSet[RecorderBase] = weakref.WeakSet()


class RecorderBase:
    """Owns the writer; subclasses turn their calls into drawings. Use as a context manager or call close().

    `path` is the `.rrd` to write (None: stream only); `connect` a viewer URL to stream to (see
    `check_connect_url`); `spawn` starts a viewer on `spawn_port` and streams to it. The viewers are
    started and checked here, also for a child, so that their errors reach the caller. `offload` draws
    in a child process.
    """

    def __init__(
        self,
        path: str | Path | None,
        *,
        recording_id: str,
        application_id: str,
        blueprint: Callable[[], rrb.Blueprint] | None,
        canvas: Canvas,
        connect: str | None,
        spawn: bool,
        spawn_port: int,
        offload: bool,
    ) -> None:
        if path is None and connect is None and not spawn:
            raise ValueError("a recorder needs a file path, a viewer to connect to, or spawn=True")
        self.path = Path(path) if path is not None else None
        self.recording_id = recording_id
        self.streaming = connect is not None or spawn
        self._pid = os.getpid()
        self._closed = False
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        viewers = tuple(live_viewers(connect, spawn, spawn_port))
        spec = StreamSpec(self.path, application_id, recording_id, blueprint, viewers)
        self._writer: Writer = ChildWriter(spec, canvas) if offload else StreamWriter(spec, canvas)
        _OPEN_RECORDERS.add(self)

    @property
    def recorder_pid(self) -> int | None:
        """The process id of the child doing the drawing, or None when it is done in this process."""
        return self._writer.pid

    def _draw(self, drawing: Drawing) -> None:
        self._writer.draw(drawing)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close(interrupted_by=exc)

    def flush(self) -> None:
        """Send everything buffered and wait until the sinks have it (the file is readable up to here)."""
        self._flush_buffers()
        self._writer.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        """Flush, write the file's footer and move it to its final name. Safe to call twice."""
        if self._closed or os.getpid() != self._pid:  # a forked worker must not finish the parent's file
            return
        self._closed = True
        try:
            self._flush_buffers()
        finally:
            _OPEN_RECORDERS.discard(self)
            self._writer.close(describe(interrupted_by) if interrupted_by is not None else None)

    def log_field(
        self,
        name: str,
        lat_grid: np.ndarray,
        lon_grid: np.ndarray,
        values: np.ndarray,
        *,
        step: int | None = None,
        sim_time_s: float | None = None,
        train_step: int | None = None,
        value_range: tuple[float, float] | None = None,
    ) -> np.ndarray:
        """An uncertainty field: `values[i, j]` at (`lat_grid[i]`, `lon_grid[j]`), as a colour-mapped image
        (north up, west left) and as coloured points on the map, at the times given (`step`, `sim_time_s`
        in an episode; `train_step` in training; none: for the whole run). Returns the image as drawn.
        Raises ValueError when the shapes do not match."""
        times = {"step": step, "sim_time_s": sim_time_s, "train_step": train_step}
        field = Field.on_grid(name, lat_grid, lon_grid, values, value_range, **times)
        self._draw(field)
        return field.image

    def _flush_buffers(self) -> None:
        """Subclasses draw what they buffered here."""


@atexit.register
def _close_open_recorders() -> None:
    """Recorders never closed (no `with`, Ctrl-C outside one) still get complete files at exit."""
    for recorder in list(_OPEN_RECORDERS):
        recorder.close()
