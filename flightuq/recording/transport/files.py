"""Recording files: where one is written until complete, whether it is, and completing one a killed run left.

A process killed outright (SIGKILL, power loss) while it holds a stream leaves `<name>.partial.rrd`
without its footer; Rerun reads it as it is, and `repair` rewrites it as a complete file.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import rerun_bindings
import rerun_cli
from rerun.chunk import RrdReader

from flightuq.errors import ConfigError
from flightuq.fileio import default_file_mode

_PARTIAL = ".partial"


def partial_path(path: Path) -> Path:
    """Where a recording is written until it is complete."""
    return path.with_name(path.stem + _PARTIAL + (path.suffix or ".rrd"))


def has_footer(path: str | Path) -> bool:
    """Whether the file is complete (written to the end by a closed recorder)."""
    return bool(rerun_bindings.check_for_rrd_footer(str(path)))


def rerun_executable() -> list[str]:
    """The `rerun` CLI that rerun-sdk bundles, run directly: `python -m rerun` first imports the whole SDK
    (~1 s a call) only to start it."""
    if "RERUN_CLI_PATH" in os.environ:
        return [os.environ["RERUN_CLI_PATH"]]
    folder = Path(rerun_cli.__file__).parent
    for candidate in (
        folder / "Rerun.app" / "Contents" / "MacOS" / "Rerun",
        folder / "rerun",
        folder / "rerun.exe",
    ):
        if candidate.is_file():
            return [str(candidate)]
    return [sys.executable, "-m", "rerun"]


def rerun_cli_run(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run the `rerun` CLI with `args`, its output captured."""
    return subprocess.run(
        [*rerun_executable(), *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def _last_line(result: subprocess.CompletedProcess[str]) -> str:
    lines = (result.stderr + result.stdout).strip().splitlines()
    return lines[-1].strip() if lines else f"exit code {result.returncode}"


def check_recording(path: str | Path, what: str = "recording") -> Path:
    """An existing `.rrd` file; raises ConfigError naming it and what is allowed."""
    path = Path(path)
    if path.suffix != ".rrd":
        raise ConfigError(f"{what} {path}: not a .rrd file; allowed: a Rerun recording FILE.rrd")
    if not path.is_file():
        raise ConfigError(
            f"{what} {path}: no such file; allowed: an existing .rrd "
            "(e.g. the <name>.partial.rrd a killed run left)"
        )
    return path


EMPTY = "holds no Rerun recording"


def verify(path: str | Path) -> tuple[bool, str]:
    """`rerun rrd verify FILE`: (passed, its output). A file Rerun reads nothing from (empty, a few bytes)
    "verifies" as "0 files verified without error"; that is no pass: (False, "<path>: holds no ...")."""
    result = rerun_cli_run("rrd", "verify", str(path))
    output = (result.stdout + result.stderr).strip()
    counted = re.search(r"(\d+) files? verified", output)
    if result.returncode == 0 and counted is not None and int(counted[1]) == 0:
        return False, f'"{path}": {EMPTY} (rerun rrd verify: {counted[0]})'
    return result.returncode == 0, output


def repaired_path(path: Path) -> Path:
    """Where `repair` writes by default: the name without `.partial` (`run.partial.rrd` -> `run.rrd`),
    or `<name>.repaired.rrd` for a name without it."""
    if path.stem.endswith(_PARTIAL):
        return path.with_name(path.stem.removesuffix(_PARTIAL) + path.suffix)
    return path.with_name(path.stem + ".repaired" + path.suffix)


def repair(path: str | Path, out: str | Path | None = None, *, overwrite: bool = False) -> Path:
    """Rewrite an incomplete recording (e.g. the `.partial.rrd` of a killed run) as a complete one, at
    `out` (default: `repaired_path`), written atomically. Returns where it wrote.

    Raises ConfigError when `path` is not an existing .rrd, `out` is not a .rrd or exists (unless
    `overwrite`), or Rerun cannot read the file."""
    src = check_recording(path)
    dst = Path(out) if out is not None else repaired_path(src)
    if dst.suffix != ".rrd":
        raise ConfigError(f"output {dst}: not a .rrd name; allowed: FILE.rrd")
    if dst.resolve() == src.resolve():
        raise ConfigError(f"output {dst}: is the file to repair; give another FILE.rrd")
    if not dst.parent.is_dir():
        raise ConfigError(f"output {dst}: no folder {dst.parent}; give FILE.rrd in an existing folder")
    if dst.exists() and not overwrite:
        raise ConfigError(
            f"output {dst}: exists already; give another FILE.rrd (--out) or overwrite it (--force)"
        )
    fd, name = tempfile.mkstemp(dir=dst.parent, prefix=f".{dst.stem}.", suffix=".rrd")
    os.close(fd)
    tmp = Path(name)
    try:
        result = rerun_cli_run("rrd", "optimize", str(src), "-o", str(tmp))
        if result.returncode != 0:
            raise ConfigError(f"recording {src}: Rerun cannot read it ({_last_line(result)})")
        if not RrdReader(tmp).recordings():  # Rerun reads a file of anything else as an empty one
            raise ConfigError(f"recording {src}: holds no Rerun recording; allowed: a .rrd Rerun wrote")
        os.chmod(tmp, default_file_mode())  # mkstemp's 0600, else: the repaired file like every other
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    return dst
