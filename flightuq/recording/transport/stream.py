"""Drawings sent to one `rr.RecordingStream` in this process: to a `.rrd` written atomically and to live
viewers.

Each writer owns one explicit stream (never the global `rr.init` one) with an explicit recording id. The
default layout (blueprint) is stored with the data, so a file opens laid out. Data goes to
`<name>.partial.rrd` next to the target, renamed to `<name>.rrd` once complete (footer written).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import rerun as rr
import rerun.blueprint as rrb

from flightuq.recording.content.canvas import Canvas, Drawing
from flightuq.recording.content.events import RunInterrupted
from flightuq.recording.transport import columns
from flightuq.recording.transport.files import partial_path


@dataclass(frozen=True)
class StreamSpec:
    """Where a recording goes: the `.rrd` to write (None: none) and the live viewers' URLs, already
    checked (`viewers.live_viewers`); `blueprint` builds the stored layout where the stream is made."""

    path: Path | None
    application_id: str
    recording_id: str
    blueprint: Callable[[], rrb.Blueprint] | None
    viewers: tuple[str, ...] = ()


class Writer(Protocol):
    """Draws drawings into a recording, here (`StreamWriter`) or in a child process (`ChildWriter`)."""

    @property
    def pid(self) -> int | None: ...

    def draw(self, drawing: Drawing) -> None: ...

    def flush(self) -> None: ...

    def close(self, interrupted: str | None) -> None: ...


class StreamWriter:
    """Draws on its canvas and sends the batches to its stream in this process."""

    pid = None

    def __init__(self, spec: StreamSpec, canvas: Canvas) -> None:
        self.spec = spec
        self.canvas = canvas
        self.stream = rr.RecordingStream(spec.application_id, recording_id=spec.recording_id)
        # Wall-clock timelines would make two runs with the same seed differ; we log on our own timelines.
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        sinks: list[Any] = [rr.GrpcSink(url) for url in spec.viewers]
        if spec.path is not None:
            sinks.insert(0, rr.FileSink(str(partial_path(spec.path))))
        blueprint = spec.blueprint() if spec.blueprint is not None else None
        self.stream.set_sinks(*sinks, default_blueprint=blueprint)

    def draw(self, drawing: Drawing) -> None:
        columns.send(self.stream, *drawing.draw(self.canvas))

    def flush(self) -> None:
        """Wait until the sinks have everything sent (the file is readable up to here)."""
        self.stream.flush()

    def close(self, interrupted: str | None) -> None:
        """Note why the run stopped early (`interrupted`), write the file's footer and move it to its
        final name."""
        path = self.spec.path
        try:
            if interrupted is not None:
                self.draw(RunInterrupted(interrupted))
            try:
                self.stream.flush()
            except RuntimeError as e:  # the live viewer went away; the file sink is still complete
                print(f"flightuq: live Rerun stream lost ({e}); the file is still written", file=sys.stderr)
        finally:
            self.stream.disconnect()  # drops the file sink, which writes the footer
            if path is not None and partial_path(path).exists():
                partial_path(path).replace(path)
