"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "evaluate a trained agent"


def register(subparsers: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import EvaluateOptions

    p = subparsers.add_parser(
        "evaluate",
        help=HELP,
        description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
        "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
    )
    add_options(p, EvaluateOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.evaluate import evaluate
    from flightuq.workflows.options import EvaluateOptions

    evaluate(options_from(args, EvaluateOptions))
    return 0
