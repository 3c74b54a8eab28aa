"""A training run's folder: made (or found) and locked before anything is written, its start-up files, and
its records cut back to a checkpoint on resume.

The lock: `RunLock` holds `fcntl.flock` on LOCK_FILE in the folder for as long as one trainer writes there,
so a second `flightuq train` on the same folder (a new run or a resume) is refused in one line. The kernel
drops the lock when the process ends, however it ends (a crash, kill -9), so a stale lock never blocks.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightuq.agent.checkpoint import CHECKPOINT_DIR, checkpoint_paths
from flightuq.errors import ConfigError
from flightuq.run_files import (
    CONFIG_FILE,
    DIVERGED_FILE,
    EVALS_FILE,
    LOCK_FILE,
    METRICS_FILE,
    MODEL_FILE,
    PARENT_FILE,
    RUN_ENTRIES,
    RUNAWAY_FILE,
    SCENARIO_FILE,
    keep_lines,
    read_record,
    write_record,
)


class RunLock:
    """An exclusive lock on run folder `out` (module docstring); `option` names the folder in the refusal."""

    def __init__(self, out: Path, option: str) -> None:
        self.path = out / LOCK_FILE
        self._fd: int | None = None
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as e:
            raise ConfigError(f"{option} {out}: cannot write there ({e.strerror})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(self._fd)
            self.release()
            raise ConfigError(
                f"{option} {out}: another training run is writing there"
                + (f" (process {holder})" if holder else "")
                + "; wait for it to end or give another --out"
            ) from None
        os.ftruncate(self._fd, 0)
        os.write(self._fd, f"{os.getpid()}\n".encode())

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __del__(self) -> None:  # a trainer dropped without close(): its folder is free again
        self.release()


def _read_pid(fd: int) -> str:
    with contextlib.suppress(OSError, ValueError):
        return str(int(os.pread(fd, 32, 0).decode().strip()))
    return ""


def open_run_folder(out: Path, *, resume: bool) -> tuple[RunLock, bool]:
    """(the lock on `out`, whether this call made the folder). A new run's folder is made where missing; a
    path that is a file, or that cannot be made or written, is one ConfigError line."""
    option = "--resume" if resume else "--out"
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{option} {out}: is a file; allowed: a folder (new or existing)")
    made = False
    if not resume:
        try:
            made = not out.exists()
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ConfigError(f"{option} {out}: cannot make the folder ({e.strerror})") from None
    try:
        return RunLock(out, option), made
    except BaseException:
        if made:
            remove_if_only_lock(out)
        raise


def remove_if_only_lock(out: Path) -> None:
    """Remove a folder this start made and left holding nothing but its lock file."""
    with contextlib.suppress(OSError):
        (out / LOCK_FILE).unlink(missing_ok=True)
        out.rmdir()


def foreign_entries(out: Path) -> list[str]:
    """The entries of an existing folder that is not a run of ours (no config.json) which a run would not
    have written: `flightuq train --out` refuses such a folder rather than mix its files with a run's."""
    if not out.is_dir() or (out / CONFIG_FILE).exists():
        return []
    return sorted(p.name for p in out.iterdir() if p.name not in RUN_ENTRIES and not _atomic_temp(p.name))


def _atomic_temp(name: str) -> bool:
    """A temporary file of `fileio.atomic_open` (a writer killed before its rename leaves one)."""
    return name.startswith(".") and name.endswith(".tmp")


def interrupted_start(out: Path) -> bool:
    """A run folder whose training stopped before its first checkpoint: a config, but no checkpoint and no
    final model (nothing to resume from)."""
    return (out / CONFIG_FILE).is_file() and not checkpoint_paths(out) and not (out / MODEL_FILE).is_file()


def start_run_folder(
    out: Path,
    config: dict[str, Any],
    scenario: dict[str, Any] | None,
    parent: dict[str, Any] | None,
    say: Callable[[str], None],
) -> None:
    """A new run's files in its (locked) folder: config.json, scenario.json, parent.json, empty metrics and
    evaluations. A folder holding a run is refused unless that run stopped before its first checkpoint
    (nothing to resume, nothing lost by starting again)."""
    if (out / CONFIG_FILE).exists():
        if not interrupted_start(out):
            raise ConfigError(f"--out {out}: a run already exists there (use --resume {out} or a new --out)")
        say(f"{out}: a start stopped before its first checkpoint; starting it again")
        for name in (RUNAWAY_FILE, DIVERGED_FILE):
            (out / name).unlink(missing_ok=True)
    (out / CHECKPOINT_DIR).mkdir(exist_ok=True)
    write_record(out, CONFIG_FILE, config)
    if scenario is not None:
        write_record(out, SCENARIO_FILE, scenario)
    if parent is not None:
        write_record(out, PARENT_FILE, parent)
    else:
        (out / PARENT_FILE).unlink(missing_ok=True)  # left by a start stopped before its checkpoint
    for name in (METRICS_FILE, EVALS_FILE):
        (out / name).write_text("")


def cut_back_to(out: Path, step: int) -> dict[str, Any] | None:
    """On resume from the checkpoint at `step`: the records written after it describe steps that will be
    trained again, so they go (a line cut short by a kill is dropped on reading); likewise a runaway flagged
    after it (the retrained steps flag it again if it recurs). Returns the runaway record kept, if any."""
    for name in (METRICS_FILE, EVALS_FILE):
        keep_lines(out, name, lambda record: record["step"] <= step)
    record = read_record(out, RUNAWAY_FILE)
    if record is not None and record["step"] > step:
        (out / RUNAWAY_FILE).unlink()
        return None
    return record
