"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

import argparse

from flightuq.arguments import OUT_FILE
from flightuq.commands.options import workflow_command

HELP = "evaluate a trained agent"
register, run = workflow_command(
    "evaluate",
    HELP,
    "EvaluateOptions",
    "flightuq.workflows.evaluate:evaluate",
    after=lambda p: p.add_argument(  # the old name of --out, kept for scripts
        "--output", dest="out", type=OUT_FILE, default=argparse.SUPPRESS, help=argparse.SUPPRESS
    ),
    description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
    "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
)
