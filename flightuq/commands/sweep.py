"""`flightuq sweep CONFIG.toml`: train a grid of runs into one sweep folder, on a local pool or on Ray."""

from flightuq.commands.options import workflow_command

HELP = "train a grid of runs (train options x seeds x scenarios) into one folder"
register, run = workflow_command(
    "sweep",
    HELP,
    "SweepOptions",
    "flightuq.workflows.sweep:sweep",
    description="Train every run of a sweep config (TOML: [train] options, [grid] lists, [[group]]s; "
    "see docs/study.md) into one sweep folder. Keys are the config's field names (total_steps, "
    "ensemble_size, lambda_e, seed, scenario, ...; `flightuq train --help` names each field's option), "
    "not the option flags. Runs already done are skipped, interrupted ones resume "
    "from their checkpoints, a failed run is reported and the others go on.",
    status=lambda result: 1 if result.failed else 0,
)
