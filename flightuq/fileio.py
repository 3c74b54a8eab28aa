"""Reading and writing the project's files.

Writes are atomic: a crash or SIGKILL leaves the old file or the new one, never half of one. Reads
(`read_text`, `read_json`, `read_jsonl`, `read_toml`) decode and parse behind one error: anything wrong with
the file (missing, unreadable, not UTF-8, not valid JSON/TOML) is a `ConfigError` (or the `error` class
given) naming the file, so a corrupt file is one line on the command line, never a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from flightuq.errors import ConfigError, FlightUQError

# What the machine, not the command, can make a write fail with: a full disk or quota, a read-only or forbidden
# folder, a file too large, the device itself. The command line and the trainer report these in one line (the
# atomic writes leave no half file behind); any other OSError is a bug and raises.
WRITE_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG, errno.EIO}
)


@contextlib.contextmanager
def atomic_open(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file that replaces `path` (temp file in the same folder, fsync, os.replace) on success and
    vanishes on any exception."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, default_file_mode())  # mkstemp makes it private; give it the usual permissions
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError) and e.filename is None:
            e.filename = str(path)  # a full disk at write or fsync: name the file it was for
        raise


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Replace `path` with `data` (text is written as UTF-8) atomically."""
    with atomic_open(path) as f:
        f.write(data.encode() if isinstance(data, str) else data)


def default_file_mode() -> int:
    """The mode `open()` would give a new file here (0o666 less the umask): for files made by mkstemp,
    which are private (0o600), before they replace a user-facing file."""
    current = os.umask(0)
    os.umask(current)
    return 0o666 & ~current


def read_text(path: str | Path, *, error: type[FlightUQError] = ConfigError) -> str:
    """The file's text (UTF-8; a byte-order mark that some Windows editors write first is dropped)."""
    path = Path(path)
    try:
        return path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a file") from None
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise error(
            f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); allowed: a UTF-8 text file"
        ) from None


def read_json(path: str | Path, *, error: type[FlightUQError] = ConfigError) -> Any:
    """The file's JSON value."""
    text = read_text(path, error=error)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None


def read_jsonl(path: str | Path, *, error: type[FlightUQError] = ConfigError) -> list[Any]:
    """One JSON value per non-blank line; a last line cut short (a writer killed mid-line) is dropped."""
    lines = [line for line in read_text(path, error=error).splitlines() if line.strip()]
    records = []
    for i, line in enumerate(lines, 1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            if i == len(lines):
                break
            raise error(f"{path}: line {i} is not valid JSON ({e.msg})") from None
    return records


def read_toml(path: str | Path, *, error: type[FlightUQError] = ConfigError) -> dict[str, Any]:
    """The file's TOML table."""
    text = read_text(path, error=error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({e})") from None
