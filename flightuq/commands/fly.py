"""`flightuq fly`: fly episodes with a controller on either backend, print the outcomes, record them."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "fly episodes with a controller, print outcomes, record them"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import FlyOptions

    p = sub.add_parser("fly", help=HELP)
    add_options(p, FlyOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.fly import fly
    from flightuq.workflows.options import FlyOptions

    fly(options_from(args, FlyOptions))
    return 0
