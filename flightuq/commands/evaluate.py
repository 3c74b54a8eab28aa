"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from __future__ import annotations

import argparse

from flightuq.commands import options
from flightuq.commands.types import COUNT, NON_NEGATIVE, OUT_FILE, RUN_FOLDER

HELP = "evaluate a trained agent"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help=HELP,
        description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
        "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
    )
    p.add_argument("run", metavar="RUN", type=RUN_FOLDER, help="run folder written by `flightuq train`")
    p.add_argument("--episodes", type=COUNT, default=100, help="episodes to fly (default: 100)")
    options.add_backend_option(p)
    p.add_argument("--scenario", default=None, help="scenario to fly (default: the run's own)")
    options.add_seed_option(p, 12345, "seed of the start conditions")
    p.add_argument("--output", type=OUT_FILE, default=None, help="also write the JSON to this file")
    options.add_recording_options(p, default=True)
    p.add_argument(
        "--record-episodes",
        type=NON_NEGATIVE,
        default=5,
        help="episodes to record (the first ones, same starts as the evaluation; default 5), into "
        "RUN/evaluate/<backend>-seed<seed>/episodes.rrd",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.evaluate import EvaluateOptions, evaluate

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
