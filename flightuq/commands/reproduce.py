"""`flightuq reproduce [--scale quick|paper] [--out DIR] [--report-only DIR]`: the paper's study, end to end."""

from flightuq.commands.options import workflow_command

HELP = "run the paper's study (sweep + figures + report.md), or rebuild its report"
register, run = workflow_command(
    "reproduce",
    HELP,
    "ReproduceOptions",
    "flightuq.workflows.reproduce:reproduce",
    description="Train the study's runs (studies/<scale>.toml: the four agents over seeds, lambda_e = 1, "
    "an extended grid), then write Figures 1-3, a Rerun recording and report.md with a verdict per "
    "finding into <out>/report. See docs/study.md.",
)
