"""Argument types every command uses: numbers with their allowed range, and paths checked for what they must be.

Each type raises `argparse.ArgumentTypeError` with "VALUE: what is allowed"; the command line's parser turns
that into one line naming the option (`flightuq.cli`). `tests/test_cli_inputs.py` walks every command's
options and fails for a bare `int`, `float` or `Path` type, so a new option cannot skip these checks.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Integer:
    """An integer (decimal digits, no '1e3') of at least `low` (None: any)."""

    low: int | None = None
    __name__ = "integer"  # argparse names the type in some messages

    def __call__(self, text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            floor = "" if self.low is None else f" of at least {self.low}"
            raise argparse.ArgumentTypeError(
                f"{text}: must be an integer{floor} in digits, e.g. 1000"
            ) from None
        if self.low is not None and value < self.low:
            raise argparse.ArgumentTypeError(f"{text}: must be at least {self.low}")
        return value


@dataclass(frozen=True)
class Number:
    """A finite number, greater than `low` (`strict`) or at least `low`; None: any finite number."""

    low: float | None = None
    strict: bool = False
    __name__ = "number"

    def __call__(self, text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text}: {self.allowed}") from None
        below = self.low is not None and (value <= self.low if self.strict else value < self.low)
        if not math.isfinite(value) or below:
            raise argparse.ArgumentTypeError(f"{text}: {self.allowed}")
        return value

    @property
    def allowed(self) -> str:
        if self.low is None:
            return "must be a finite number"
        return f"must be a finite number {'>' if self.strict else '>='} {self.low:g}"


@dataclass(frozen=True)
class PathArg:
    """A path that must be (or, for an output, may become) `kind`:
    - "folder-out": a folder to write into, created if missing, so not an existing file, and writable;
    - "file-out": a file to write, not an existing folder, in a folder that exists and is writable;
    - "folder-in": an existing folder (a run); "file-in": an existing file."""

    kind: str
    noun: str = ""  # "run folder": no such run folder
    __name__ = "path"

    def __call__(self, text: str) -> Path:
        path = Path(text)
        noun = self.noun or ("folder" if self.kind.startswith("folder") else "file")
        problem = {  # each checked only for its own kind: an output's check makes a folder
            "folder-out": lambda: (
                f"{_is(path)}; allowed: a folder (new or existing)"
                if path.exists() and not path.is_dir()
                else unwritable(path)
            ),
            "file-out": lambda: (
                (path.is_dir() and "is a folder; allowed: a file name")
                or (not path.parent.is_dir() and f"no folder {path.parent} to write it in")
                or unwritable(path.parent)
            ),
            "folder-in": lambda: (
                not path.is_dir()
                and (f"{_is(path)}; allowed: a {noun}" if path.exists() else f"no such {noun}")
            ),
            "file-in": lambda: (
                not path.is_file()
                and (f"{_is(path)}; allowed: a {noun}" if path.exists() else f"no such {noun}")
            ),
        }[self.kind]()
        if problem:
            raise argparse.ArgumentTypeError(f"{text}: {problem}")
        return path


def unwritable(folder: Path) -> str | None:
    """Why nothing can be written into `folder` (existing or to be made), or None: a folder is made and
    removed in it, or in its nearest existing parent, as making it would need (/proc, /sys, a read-only or
    someone else's folder fail here, before a command has done any work)."""
    base = Path(folder)
    while not base.exists() and base != base.parent:
        base = base.parent
    try:
        Path(tempfile.mkdtemp(dir=base, prefix=".flightuq-write-check-")).rmdir()
    except OSError as e:
        return f"cannot be written ({base}: {e.strerror or e}); allowed: a folder this user can write"
    return None


def not_a_folder(path: Path, noun: str = "run folder") -> str:
    """Why `path` is not the folder wanted, for a message: "no such run folder", or what it is instead
    ("is a file; allowed: a run folder")."""
    return f"{_is(path)}; allowed: a {noun}" if path.exists() else f"no such {noun}"


def _is(path: Path) -> str:
    """What an existing path is, for a message: "is a folder", "is a file", or neither (a device, a pipe)."""
    if path.is_dir():
        return "is a folder"
    return "is a file" if path.is_file() else "is neither a file nor a folder"


MAX_GRID_POINTS = 2000  # per axis of a field's grid (`flightuq field --grid`, `flightuq train --field-grid`)


def grid_shape(text: str) -> tuple[int, int] | None:
    """ "61x121" -> (61, 121); None unless two integers in digits joined by an x (spaces allowed). The
    range, 2..MAX_GRID_POINTS per axis, is the caller's to check and word."""
    parts = str(text).lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        return None
    return int(parts[0]), int(parts[1])


SEED = Integer(0)  # numpy and Gymnasium take non-negative seeds only
COUNT = Integer(1)
NON_NEGATIVE = Integer(0)
OUT_FOLDER = PathArg("folder-out")
OUT_FILE = PathArg("file-out")
RUN_FOLDER = PathArg("folder-in", "run folder")
IN_FOLDER = PathArg("folder-in")
IN_FILE = PathArg("file-in")
