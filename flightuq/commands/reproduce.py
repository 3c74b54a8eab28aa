"""`flightuq reproduce [--scale quick|paper|paper-1m] [--seeds N] [--out DIR] [--report-only DIR]`: the paper's study."""

from flightuq.commands.options import workflow_command

HELP = "run the paper's study (sweep + figures + report.md), or rebuild its report"
register, run = workflow_command(
    "reproduce",
    HELP,
    "ReproduceOptions",
    "flightuq.workflows.reproduce:reproduce",
    description="Train the study's runs (studies/<scale>.toml: the four agents over seeds with replicate "
    "seeds of Agent+0, lambda_e = 1, an extended grid where the scale has one), then write Figures 1-3, a "
    "Rerun recording and report.md with a verdict per finding (the 95 % CI over seeds against its "
    "threshold) into <out>/report. Resumable. See docs/study.md.",
)
