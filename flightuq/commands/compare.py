"""`flightuq compare`: the same episodes on the kinematic and the JSBSim backend, open and closed loop.

Writes `compare.md` and `compare.json` (and, unless --no-record, `compare.rrd` with the tracks side by
side) into the run folder and prints the Markdown report.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flightuq.commands.fly import add_recording_options, connect_url, run_folder
from flightuq.compare import EpisodeComparison, markdown_report, timed_comparison
from flightuq.controllers import load_controller
from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.rollout import to_trace
from flightuq.scenario import DEFAULT_SCENARIO, load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="fly the same episodes on both backends and report how they diverge")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="bundled name or .toml path (default: paper)")
    p.add_argument(
        "--controller", default="baseline", help="'baseline' or a training run folder / checkpoint"
    )
    p.add_argument("--episodes", type=int, default=5, help="episodes per backend (default: 5)")
    p.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k (default: 0)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: runs/compare-<time>)")
    add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes}: must be at least 1")
    scenario = load_scenario(args.scenario)
    policy = load_controller(args.controller, scenario)
    folder = run_folder(args.out, "compare")
    recorder = None
    if args.record or args.rerun_connect is not None or args.rerun_spawn:
        from flightuq.recording import CompareRecorder

        recorder = CompareRecorder(
            folder / "compare.rrd" if args.record else None,
            recording_id=f"compare-{folder.name}",
            scenario=scenario,
            connect=connect_url(args),
            spawn=args.rerun_spawn,
        )

    def record(c: EpisodeComparison) -> None:
        if recorder is not None:
            recorder.log_comparison(
                c.index,
                {
                    "kinematic": to_trace(c.kinematic),
                    "jsbsim": to_trace(c.jsbsim),
                    "jsbsim_open_loop": to_trace(c.jsbsim_open_loop),
                },
            )

    try:
        _, report = timed_comparison(
            scenario,
            policy,
            controller=args.controller,
            episodes=args.episodes,
            seed=args.seed,
            on_episode=record,
        )
    finally:
        if recorder is not None:
            recorder.close()
    text = markdown_report(report)
    atomic_write(folder / "compare.json", json.dumps(report, indent=2) + "\n")
    atomic_write(folder / "compare.md", text)
    print(text)
    print(
        f"run folder: {folder}"
        + (f"  (open the recording: rerun {folder / 'compare.rrd'})" if args.record else "")
    )
    return 0
