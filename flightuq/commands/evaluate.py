"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightuq.commands import options
from flightuq.workflows.evaluate import EvaluateOptions, evaluate


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained agent",
        description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
        "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
    )
    p.add_argument("run", type=Path, help="run folder written by `flightuq train`")
    p.add_argument("--episodes", type=int, default=100, help="episodes to fly (default: 100)")
    options.add_backend_option(p)
    p.add_argument("--scenario", default=None, help="scenario to fly (default: the run's own)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the start conditions (default: 12345)")
    p.add_argument("--output", type=Path, default=None, help="also write the JSON to this file")
    options.add_recording_options(p, default=True)
    p.add_argument(
        "--record-episodes",
        type=int,
        default=5,
        help="episodes to record (the first ones, same starts as the evaluation; default 5), into "
        "RUN/evaluate/<backend>-seed<seed>/episodes.rrd",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    evaluate(
        EvaluateOptions(
            run=args.run,
            episodes=args.episodes,
            backend=args.backend,
            scenario=args.scenario,
            seed=args.seed,
            output=args.output,
            record_episodes=args.record_episodes,
            recording=options.recording_options(args),
        )
    )
    return 0
