"""`flightuq fly`: fly episodes with a controller on either backend, print the outcomes, record them."""

from __future__ import annotations

import argparse

from flightuq.commands import options

HELP = "fly episodes with a controller, print outcomes, record them"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help=HELP)
    options.add_scenario_option(p)
    options.add_backend_option(p)
    options.add_controller_option(p)
    options.add_episodes_options(p, episodes=5, command="fly")
    options.add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.fly import FlyOptions, fly

    fly(
        FlyOptions(
            scenario=args.scenario,
            backend=args.backend,
            controller=args.controller,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            recording=options.recording_options(args),
        )
    )
    return 0
