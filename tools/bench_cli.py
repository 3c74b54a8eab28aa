"""Start-up latency of the command line: wall and CPU time of small commands, each the best of --repeat fresh
processes, before (the package at --baseline, default the last commit before the one inference object) and
after (the working tree), the two sides' processes alternating, with the ratios.

    .venv/bin/python tools/bench_cli.py [--repeat 5] [--run RUN] [--baseline REV|none]

Floors: `flightuq --help` and `flightuq scenario list` <= 0.3 s; `flightuq evaluate RUN --episodes 5`
<= 2 s on the kinematic backend. Without --run a tiny run is trained into a temporary folder first (~10 s).
The best of several runs is reported because the machine is shared: the minimum is the cost of the command,
the rest is other people's load. Also prints `python -c pass` and `import flightuq` as the floor under all,
and `import torch`: evaluate loads the policy into numpy (`flightuq.agent.inference`, numpy backend) to stay under it.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

from baseline import BEFORE, ROOT, baseline_package

FLOORS = {"flightuq --help": 0.3, "flightuq scenario list": 0.3, "flightuq evaluate RUN --episodes 5": 2.0}


def best_of(
    argv: list[str], repeat: int, cwd: Path, roots: dict[str, Path]
) -> dict[str, tuple[float, float]]:
    """(best wall s, best CPU s: user + system of the process and its children) of `argv` per side (its
    package root first on PYTHONPATH), sides alternating. On a busy machine the CPU time is the steadier."""
    times: dict[str, list[tuple[float, float]]] = {side: [] for side in roots}
    for _ in range(repeat):
        for side, root in roots.items():
            env = {**os.environ, "PYTHONPATH": str(root)}
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(argv, cwd=cwd, check=True, capture_output=True, env=env)
            wall = time.perf_counter() - start
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
            times[side].append((wall, cpu))
    return {side: (min(w for w, _ in t), min(c for _, c in t)) for side, t in times.items()}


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
        print(
            "best wall s / best CPU s of each side; ratios before/after (CPU time is the steadier when busy)"
        )
        print(
            f"{'command':<54s} " + " ".join(f"{side + ' wall':>12s} {side + ' CPU':>11s}" for side in roots),
            end="",
        )
        print(
            f"  {'wall ratio':>10s} {'CPU ratio':>9s}" if "before" in roots else "", "  floor (after, wall)"
        )
        for name, argv in cases.items():
            seconds = best_of(argv, args.repeat, cwd, roots)
            floor = FLOORS.get(name)
            after = seconds["after"]
            verdict = "" if floor is None else f"<= {floor:g} s {'ok' if after[0] <= floor else 'OVER'}"
            shown = " ".join(f"{seconds[side][0]:12.3f} {seconds[side][1]:11.3f}" for side in roots)
            ratio = ""
            if "before" in roots:
                was = seconds["before"]
                ratio = f"  {was[0] / after[0]:9.2f}x {was[1] / after[1]:8.2f}x"
            print(f"{name:<54s} {shown}{ratio}  {verdict}", flush=True)


if __name__ == "__main__":
    main()
