"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from flightuq.commands.options import workflow_command

HELP = "evaluate a trained agent"
register, run = workflow_command(
    "evaluate",
    HELP,
    "EvaluateOptions",
    "flightuq.workflows.evaluate:evaluate",
    description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
    "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
)
