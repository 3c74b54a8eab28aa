"""`flightuq explore [--scale quick|full] [--seeds N] [--out DIR] [--report-only DIR]`: the exploration study."""

from flightuq.commands.options import workflow_command

HELP = "run the exploration study (sparse rewards x lambda_e: sweep + verdicts + report.md), or rebuild its report"
register, run = workflow_command(
    "explore",
    HELP,
    "ExploreOptions",
    "flightuq.workflows.explore:explore",
    description="Does the epistemic bonus simplify reward design? Train the study's runs "
    "(studies/exploration*.toml: rungs of the sparse ladder x lambda_e x target rule x seeds, plus replicate "
    "seeds of lambda_e = 0), then measure steps to first and to 90 % success, the area under the success "
    "curve, final success, state coverage and runaways, give a verdict per goal distance and overall by the "
    "95 % CI over seeds beside the control's noise floor, and write the figures and report.md into the study "
    "folder. Resumable: finished runs are skipped. See docs/exploration.md.",
    status=lambda result: 1 if result.failed else 0,
)
