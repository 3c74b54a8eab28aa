"""Start-up latency of the command line: wall time of small commands, each the best of --repeat fresh processes.

    .venv/bin/python tools/bench_cli.py [--repeat 5] [--run RUN]

Floors: `flightuq --help` and `flightuq scenario list` <= 0.3 s; `flightuq evaluate RUN --episodes 5`
<= 2 s on the kinematic backend. Without --run a tiny run is trained into a temporary folder first (~10 s).
The best of several runs is reported because the machine is shared: the minimum is the cost of the command,
the rest is other people's load. Also prints `python -c pass` and `import flightuq` as the floor under all,
and `import torch`: evaluate loads the policy into numpy (`flightuq.agent.numpy_networks`) to stay under it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLOORS = {"flightuq --help": 0.3, "flightuq scenario list": 0.3, "flightuq evaluate RUN --episodes 5": 2.0}


def best_of(argv: list[str], repeat: int, cwd: Path) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        subprocess.run(argv, cwd=cwd, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return min(times)


def tiny_run(folder: Path) -> Path:
    run = folder / "run"
    train = ["train", "--steps", "1500", "--ensemble", "2", "--hidden", "16", "--learning-starts", "500"]
    subprocess.run(
        [sys.executable, "-m", "flightuq.cli", *train, "--no-progress", "--out", str(run)],
        check=True,
        capture_output=True,
    )
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="processes per command (default 5)")
    parser.add_argument(
        "--run", type=Path, default=None, help="a trained run for evaluate (default: train one)"
    )
    args = parser.parse_args()
    cli = [sys.executable, "-m", "flightuq.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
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
        }  # fmt: skip
        print(f"{'command':<54s} {'best s':>7s}  floor")
        for name, argv in cases.items():
            seconds = best_of(argv, args.repeat, cwd)
            floor = FLOORS.get(name)
            verdict = "" if floor is None else f"<= {floor:g} s {'ok' if seconds <= floor else 'OVER'}"
            print(f"{name:<54s} {seconds:7.3f}  {verdict}", flush=True)


if __name__ == "__main__":
    main()
