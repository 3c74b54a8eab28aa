"""`flightuq explore [--scale quick|full] [--out DIR] [--report-only DIR]`: the exploration study."""

from flightuq.commands.options import workflow_command

HELP = "run the exploration study (sparse rewards x lambda_e: sweep + verdicts + report.md), or rebuild its report"
register, run = workflow_command(
    "explore",
    HELP,
    "ExploreOptions",
    "flightuq.workflows.explore:explore",
    description="Does the epistemic bonus simplify reward design? Train the study's runs "
    "(studies/exploration*.toml: the sparse ladder sparse-0.5/-1/-3 x lambda_e x target rule x seeds), "
    "then measure steps to first and to 90 % success, final success, state coverage and runaways, give "
    "a verdict per goal distance and overall, and write the figures and report.md into the study folder. "
    "Resumable: finished runs are skipped. See docs/exploration.md.",
    status=lambda result: 1 if result.failed else 0,
)
