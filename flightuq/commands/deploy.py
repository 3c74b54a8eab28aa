"""`flightuq deploy RUN`: fly a trained run with and without the uncertainty monitor; tables, JSON, recording,
PNG."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from flightuq.commands.options import workflow_command

HELP = "fly a trained agent behind its uncertainty monitor, compared with the agent alone"


def _add_operator_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--operator", action="store_true", help="print each switch the moment it happens")


def _operator(event: Any) -> None:  # the live notification an operator display would subscribe to
    print(f"operator: {event.describe()}", file=sys.stderr, flush=True)


register, run = workflow_command(
    "deploy",
    HELP,
    "DeployOptions",
    "flightuq.workflows.deploy:deploy",
    description="The policy flies while its normalised uncertainty at (s, pi(s)) stays under the threshold; "
    "above it a contingency takes over until the score falls under --release for --dwell decisions. The "
    "same starts are flown without the monitor. Writes deploy.json, deploy.md, deploy.rrd and figure2.png "
    "(the paper's Figure 2); RUN/normalisation.json is computed from the replay buffer on first use.",
    before={"out": _add_operator_option},
    given=lambda args: {"on_switch": [_operator] if args.operator else []},
)
