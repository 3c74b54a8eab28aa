"""`flightuq safety [--scale quick|full] [--out DIR] [--runs-on local|ray] [--report-only DIR]`: the safety
study (docs/safety.md)."""

from flightuq.commands.options import workflow_command

HELP = "run the safety study (does the uncertainty monitor make flights safer?), or rebuild its report"
register, run = workflow_command(
    "safety",
    HELP,
    "SafetyOptions",
    "flightuq.workflows.safety:safety",
    description="Train the study's agents (studies/safety*.toml), fly each on paired starts by the policy "
    "alone, the baseline, the monitor per channel x threshold x contingency and a random-switching control "
    "of each, over distribution shifts; then write report.md, safety.json and the figures: failure rates "
    "and costs as paired differences with hierarchical bootstrap CIs, AUROC of the scores for failure, "
    "risk-coverage curves, conformal thresholds, and a verdict per shift and arm. Resumable: every "
    "(agent, shift, arm) is one file, skipped when present. See docs/safety.md.",
    status=lambda result: 1 if result.failed else 0,
)
