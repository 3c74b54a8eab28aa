"""The package as it was at a git revision, beside the working tree's, for benchmarks that print before/after
ratios measured in one run: each side runs in its own process with its own `flightuq` first on the path.

    with baseline_package("2f77806") as before:
        run_sides({"before": before, "after": ROOT}, [...])   # each side's JSON line
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
# The last commit with the four inference paths (module forward, policy_uncertainty, the fused kernel, the
# numpy copy): what the benchmarks' "before" side runs unless --baseline names another revision.
BEFORE = "2f77806"
# What a side needs of the repository: the package and the data files it reads beside it.
PACKAGE_PATHS = ("flightuq", "scenarios", "aircraft")


@contextmanager
def baseline_package(revision: str) -> Iterator[Path]:
    """A temporary folder holding PACKAGE_PATHS as committed at `revision` (git archive), to put first on
    PYTHONPATH."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", revision, *PACKAGE_PATHS],
        capture_output=True,
        check=False,
    )
    if archive.returncode != 0:
        raise SystemExit(f"--baseline {revision}: {archive.stderr.decode().strip()}")
    with tempfile.TemporaryDirectory(prefix="flightuq-baseline-") as folder:
        with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
            tar.extractall(folder, filter="data")
        yield Path(folder)


def run_sides(roots: dict[str, Path], argv: list[str]) -> dict[str, dict[str, Any]]:
    """Run `python argv --side SIDE` once per side at the same time, each with its package root first on
    PYTHONPATH: the JSON object each one's last stdout line holds, by side. At the same time, so that on a shared machine
    both sides see the same load (each measures its own CPU time); one after the other, a change in the
    others' load between the two runs moved the ratios by up to 25 %."""
    started = {
        side: subprocess.Popen(
            [sys.executable, *argv, "--side", side],
            env={**os.environ, "PYTHONPATH": str(root)},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for side, root in roots.items()
    }
    results = {}
    for side, process in started.items():
        out, err = process.communicate()
        if process.returncode != 0:
            raise SystemExit(
                f"{' '.join(argv)} --side {side} (PYTHONPATH={roots[side]}) failed:\n{err[-3000:]}"
            )
        results[side] = json.loads(out.strip().splitlines()[-1])
    return results
