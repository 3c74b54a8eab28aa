"""`flightuq demo`: the main job on the default scenario (see `flightuq.workflows.demo`)."""

from __future__ import annotations

import argparse
from typing import Any

from flightuq.commands.options import workflow_command

HELP = "the main job: train, evaluate and fly an agent on the default scenario"


def _add_deploy_option(p: argparse.ArgumentParser) -> None:
    from flightuq.workflows.options import DemoOptions

    p.add_argument(
        "--deploy",
        action=argparse.BooleanOptionalAction,
        default=True,
        help=f"also deploy the agent behind its uncertainty monitor on {DemoOptions.deploy_scenario} "
        "(default: on)",
    )


def _deploy_scenario(args: argparse.Namespace) -> dict[str, Any]:
    from flightuq.workflows.options import DemoOptions

    return {"deploy_scenario": DemoOptions.deploy_scenario if args.deploy else None}


register, run = workflow_command(
    "demo",
    HELP,
    "DemoOptions",
    "flightuq.workflows.demo:demo",
    after=_add_deploy_option,
    given=_deploy_scenario,
)
