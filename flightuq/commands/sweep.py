"""`flightuq sweep CONFIG.toml`: train a grid of runs into one sweep folder, on a local pool or on Ray."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "train a grid of runs (train options x seeds x scenarios) into one folder"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import SweepOptions

    p = sub.add_parser(
        "sweep",
        help=HELP,
        description="Train every run of a sweep config (TOML: [train] options, [grid] lists, [[group]]s; "
        "see docs/study.md) into one sweep folder. Keys are the config's field names (total_steps, "
        "ensemble_size, lambda_e, seed, scenario, ...; `flightuq train --help` names each field's option), "
        "not the option flags. Runs already done are skipped, interrupted ones resume "
        "from their checkpoints, a failed run is reported and the others go on.",
    )
    add_options(p, SweepOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.options import SweepOptions
    from flightuq.workflows.sweep import sweep

    result = sweep(options_from(args, SweepOptions))
    return 1 if result.failed else 0
