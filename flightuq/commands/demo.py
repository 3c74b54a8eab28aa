"""`flightuq demo`: the main job on the default scenario (see `flightuq.workflows.demo`)."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "the main job: train, evaluate and fly an agent on the default scenario"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import DemoOptions

    p = sub.add_parser("demo", help=HELP)
    add_options(p, DemoOptions)
    p.add_argument(
        "--deploy",
        action=argparse.BooleanOptionalAction,
        default=True,
        help=f"also deploy the agent behind its uncertainty monitor on {DemoOptions.deploy_scenario} "
        "(default: on)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.demo import demo
    from flightuq.workflows.options import DemoOptions

    demo(
        options_from(args, DemoOptions, deploy_scenario=DemoOptions.deploy_scenario if args.deploy else None)
    )
    return 0
