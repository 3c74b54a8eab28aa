"""Start-up latency of the command line: wall time of small commands, each the best of --repeat fresh processes,
before (the package at --baseline, default the last commit before the one inference object) and after (the
working tree), the two sides' processes alternating, with the ratio.

    .venv/bin/python tools/bench_cli.py [--repeat 5] [--run RUN] [--baseline REV|none]

Floors (issue 21): `flightuq --help` and `flightuq scenario list` <= 0.3 s; `flightuq evaluate RUN --episodes 5`
<= 2 s on the kinematic backend. Without --run a tiny run is trained into a temporary folder first (~10 s).
The best of several runs is reported because the machine is shared: the minimum is the cost of the command,
the rest is other people's load. Also prints `python -c pass` and `import flightuq` as the floor under all,
and `import torch`: evaluate loads the policy into numpy (`flightuq.agent.numpy_networks`) to stay under it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

from baseline import BEFORE, ROOT, baseline_package

FLOORS = {"flightuq --help": 0.3, "flightuq scenario list": 0.3, "flightuq evaluate RUN --episodes 5": 2.0}


def best_of(argv: list[str], repeat: int, cwd: Path, roots: dict[str, Path]) -> dict[str, float]:
    """The best wall time of `argv` per side (its package root first on PYTHONPATH), sides alternating."""
    times: dict[str, list[float]] = {side: [] for side in roots}
    for _ in range(repeat):
        for side, root in roots.items():
            env = {**os.environ, "PYTHONPATH": str(root)}
            start = time.perf_counter()
            subprocess.run(argv, cwd=cwd, check=True, capture_output=True, env=env)
            times[side].append(time.perf_counter() - start)
    return {side: min(t) for side, t in times.items()}


def tiny_run(folder: Path) -> Path:
    run = folder / "run"
    train = ["train", "--steps", "1500", "--ensemble", "2", "--hidden", "16", "--learning-starts", "500"]
    subprocess.run(
        [sys.executable, "-m", "flightuq.cli", *train, "--no-progress", "--out", str(run)],
        check=True,
        capture_output=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="processes per command (default 5)")
    parser.add_argument(
        "--run", type=Path, default=None, help="a trained run for evaluate (default: train one)"
    )
    parser.add_argument(
        "--baseline", default=BEFORE, help=f"git revision of the before side, or none (default {BEFORE})"
    )
    args = parser.parse_args()
    cli = [sys.executable, "-m", "flightuq.cli"]
    package = nullcontext(None) if args.baseline == "none" else baseline_package(args.baseline)
    with tempfile.TemporaryDirectory() as tmp, package as before_root:
        cwd = Path(tmp)
        roots = {"after": ROOT} if before_root is None else {"before": before_root, "after": ROOT}
        run = args.run.resolve() if args.run else tiny_run(cwd)
        cases = {
            "python -c pass": [sys.executable, "-c", "pass"],
            "import flightuq": [sys.executable, "-c", "import flightuq"],
            "import torch (none of the commands below needs it)": [sys.executable, "-c", "import torch"],
            "flightuq --help": [*cli, "--help"],
            "flightuq --version": [*cli, "--version"],
            "flightuq scenario list": [*cli, "scenario", "list"],
            "flightuq train --help": [*cli, "train", "--help"],
            "flightuq deploy --help": [*cli, "deploy", "--help"],
            "flightuq evaluate RUN --episodes 5": [*cli, "evaluate", str(run), "--episodes", "5"],
            "flightuq evaluate RUN --episodes 5 --no-record": [
                *cli, "evaluate", str(run), "--episodes", "5", "--no-record"
            ],
            "flightuq fly --controller RUN --episodes 1": [
                *cli, "fly", "--controller", str(run), "--episodes", "1", "--out", str(cwd / "fly")
            ],
        }  # fmt: skip
        header = " ".join(f"{side + ' s':>8s}" for side in roots)
        ratio = f"  {'before/after':>12s}" if "before" in roots else ""
        print(f"{'command':<54s} {header}{ratio}  floor (after)")
        for name, argv in cases.items():
            seconds = best_of(argv, args.repeat, cwd, roots)
            floor = FLOORS.get(name)
            after = seconds["after"]
            verdict = "" if floor is None else f"<= {floor:g} s {'ok' if after <= floor else 'OVER'}"
            shown = " ".join(f"{seconds[side]:8.3f}" for side in roots)
            ratio = f"  {seconds['before'] / after:11.2f}x" if "before" in roots else ""
            print(f"{name:<54s} {shown}{ratio}  {verdict}", flush=True)


if __name__ == "__main__":
    main()
