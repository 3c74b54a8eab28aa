"""The package as it was at a git revision, beside the working tree's, for benchmarks that print before/after
ratios measured in one run: each side runs in its own process with its own `flightuq` first on the path.

    with baseline_package("2f77806") as before:
        run_side(before, [...])     # PYTHONPATH=before
        run_side(ROOT, [...])       # PYTHONPATH=the working tree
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


def run_side(package_root: Path, argv: list[str]) -> dict[str, Any]:
    """Run `python argv` with `package_root` first on PYTHONPATH; the JSON object its last stdout line holds."""
    env = {**os.environ, "PYTHONPATH": str(package_root)}
    done = subprocess.run([sys.executable, *argv], env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} (PYTHONPATH={package_root}) failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])
