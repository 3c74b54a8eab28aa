"""`flightuq deploy RUN`: fly a trained run with and without the uncertainty monitor; tables, JSON, recording,
PNG."""

from __future__ import annotations

import argparse
import sys

from flightuq.commands.options import add_options, options_from

HELP = "fly a trained agent behind its uncertainty monitor, compared with the agent alone"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import DeployOptions

    p = sub.add_parser(
        "deploy",
        help=HELP,
        description="The policy flies while its normalised uncertainty at (s, pi(s)) stays under the threshold; "
        "above it a contingency takes over until the score falls under --release for --dwell decisions. The "
        "same starts are flown without the monitor. Writes deploy.json, deploy.md, deploy.rrd and figure2.png "
        "(the paper's Figure 2); RUN/normalisation.json is computed from the replay buffer on first use.",
    )
    add_options(p, DeployOptions, before={"out": _add_operator_option})
    p.set_defaults(func=run)


def _add_operator_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--operator", action="store_true", help="print each switch the moment it happens")


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.deploy import deploy
    from flightuq.workflows.options import DeployOptions

    def operator(event) -> None:  # the live notification an operator display would subscribe to
        print(f"operator: {event.describe()}", file=sys.stderr, flush=True)

    deploy(options_from(args, DeployOptions, on_switch=[operator] if args.operator else []))
    return 0
