"""`flightuq reproduce [--scale quick|paper] [--out DIR] [--report-only DIR]`: the paper's study, end to end."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "run the paper's study (sweep + figures + report.md), or rebuild its report"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import ReproduceOptions

    p = sub.add_parser(
        "reproduce",
        help=HELP,
        description="Train the study's runs (studies/<scale>.toml: the four agents over seeds, lambda_e = 1, "
        "an extended grid), then write Figures 1-3, a Rerun recording and report.md with a verdict per "
        "finding into <out>/report. See docs/study.md.",
    )
    add_options(p, ReproduceOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.options import ReproduceOptions
    from flightuq.workflows.reproduce import reproduce

    reproduce(options_from(args, ReproduceOptions))
    return 0
