"""A recording drawn in a child process, so Rerun's per-send cost leaves the episode loop's critical path.

The parent sends each drawing (plain data: an episode block, a field, some metrics) over a pipe and the
child draws it with a `StreamWriter` of its own, the writer an in-process recording uses, so the content
is the same wherever it is drawn. Sends are one-way; an error in the child is sent back at once and raised
by the parent's next call (or by `flush`/`close`). The child ignores Ctrl-C and finishes the file when
the parent closes it or when the pipe closes (a parent killed outright still leaves a complete file).

The child is forked where the OS allows it (a few ms; a spawned child would first spend ~0.5 s importing
Rerun). It keeps the parent's CPU priority: a lower one starves it behind other busy processes, and the
parent, waiting on a full pipe, with it. `close` returns once the file is complete; the child's exit is
reaped later (`_reap`), off the caller's path.
"""

from __future__ import annotations

import atexit
import multiprocessing
import multiprocessing.connection
import pickle
import select
import signal
from typing import Any

from flightuq.recording.content.canvas import Canvas, Drawing
from flightuq.recording.transport.stream import StreamSpec, StreamWriter

START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
CLOSE_TIMEOUT_S = 120.0
PARENT_ENDED = "the parent process ended before closing the recorder"
# Parent ends of every open pipe; a forked child closes the ones it inherited, so that EOF on its own
# pipe really means its parent is gone.
_PARENT_ENDS: set[multiprocessing.connection.Connection] = set()
# Children that reported their file complete and are exiting (a few ms of teardown), joined later.
_EXITING: list[multiprocessing.process.BaseProcess] = []


class RecorderProcessError(RuntimeError):
    """The recorder process ended or failed in a way that is not one of the caller's own errors."""


def describe(exc: BaseException) -> str:
    """An exception in one line: its type, and its message where it has one."""
    return type(exc).__name__ + (f": {exc}" if str(exc) else "")


def _portable(exc: BaseException) -> BaseException:
    """The exception itself if it survives pickling, else a RuntimeError with its one-line description."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(describe(exc))


def _serve(
    conn: multiprocessing.connection.Connection,
    spec: StreamSpec,
    canvas: Canvas,
    inherited: list[multiprocessing.connection.Connection],
) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it then closes us
    for other in inherited:
        other.close()
    try:
        writer = StreamWriter(spec, canvas)
    except BaseException as e:
        conn.send(("error", _portable(e)))
        return
    interrupted: str | None = PARENT_ENDED
    try:
        while True:
            try:
                kind, body = conn.recv()
            except (EOFError, OSError):
                break
            if kind == "close":
                interrupted = body
                break
            try:
                if kind == "draw":
                    writer.draw(body)
                elif kind == "flush":
                    writer.flush()
                    conn.send(("ok", None))
                if not conn.poll():  # idle: get the data to disk now, so that close() has little left to do
                    writer.flush()
            except Exception as e:
                conn.send(("error", _portable(e)))
    finally:
        try:
            writer.close(interrupted)
            conn.send(("closed", None))
        except (EOFError, OSError):
            pass  # the parent is gone; the file is finalised all the same
        except Exception as e:
            conn.send(("closed", _portable(e)))


class ChildWriter:
    """The parent's handle on a child drawing a recording: `draw` is one-way, `flush` and `close` wait."""

    def __init__(self, spec: StreamSpec, canvas: Canvas) -> None:
        _reap()
        context = multiprocessing.get_context(START_METHOD)
        self._conn, child_end = context.Pipe()
        self.process = context.Process(
            target=_serve,
            args=(child_end, spec, canvas, [self._conn, *_PARENT_ENDS]),
            name=f"flightuq-recorder-{spec.recording_id}",
        )
        self.process.start()
        child_end.close()
        _PARENT_ENDS.add(self._conn)
        self._error: BaseException | None = None
        # One poll object for the pipe: `Connection.poll()` builds a selector per call (~30 us, per call).
        self._replies = select.poll()
        self._replies.register(self._conn.fileno(), select.POLLIN)

    @property
    def pid(self) -> int | None:
        return self.process.pid

    def draw(self, drawing: Drawing) -> None:
        self._raise_reported()
        self._send(("draw", drawing))

    def flush(self) -> None:
        self._raise_reported()
        self._send(("flush", None))
        self._wait_for("ok")
        self._raise_reported()

    def close(self, interrupted: str | None) -> None:
        """Finish the file (complete when this returns) and let the child exit; raises what the child
        reported and was not raised yet."""
        finished = False
        try:
            self._send(("close", interrupted))
            self._wait_for("closed", timeout_s=CLOSE_TIMEOUT_S)
            finished = True
        finally:
            _PARENT_ENDS.discard(self._conn)
            self._conn.close()
            if finished:
                _EXITING.append(self.process)
            else:  # it died or hung: do not leave it behind (the .partial.rrd remains)
                _stop(self.process)
        self._raise_reported()

    def _send(self, message: tuple[str, Any]) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            self._died()

    def _wait_for(self, reply: str, timeout_s: float | None = None) -> None:
        while True:
            if timeout_s is not None and not self._conn.poll(timeout_s):
                raise RecorderProcessError(f"the recorder process did not answer in {timeout_s:g} s")
            try:
                kind, value = self._conn.recv()
            except (EOFError, ConnectionResetError):
                self._died()
            if kind == "error":
                self._error = self._error or value
            elif kind == reply:
                self._error = self._error or value
                return

    def _raise_reported(self) -> None:
        while self._error is None and not self._conn.closed and self._replies.poll(0):
            try:
                kind, value = self._conn.recv()
            except (EOFError, ConnectionResetError):
                self._died()
            if kind in ("error", "closed"):
                self._error = value
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _died(self) -> None:
        self.process.join(timeout=5.0)
        if self._error is not None:  # it reported why before it ended
            error, self._error = self._error, None
            raise error
        raise RecorderProcessError(
            f"the recorder process ended unexpectedly (exit code {self.process.exitcode}); "
            "its .partial.rrd holds what it had written"
        )


def _stop(process: multiprocessing.process.BaseProcess) -> None:
    process.join(timeout=CLOSE_TIMEOUT_S)
    if process.is_alive():
        process.kill()
        process.join()


def _reap() -> None:
    """Join the children that have exited since their recorders closed."""
    for process in list(_EXITING):
        if not process.is_alive():  # is_alive() reaps an exited child
            _EXITING.remove(process)


@atexit.register  # runs after the handler that closes open recorders (registered later, by recording/base.py)
def _reap_all() -> None:
    while _EXITING:
        _stop(_EXITING.pop())
