"""`flightuq explore [--scale quick|full] [--out DIR] [--report-only DIR]`: the exploration study (issue 23)."""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "run the exploration study (sparse rewards x lambda_e: sweep + verdicts + report.md), or rebuild its report"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import ExploreOptions

    p = sub.add_parser(
        "explore",
        help=HELP,
        description="Does the epistemic bonus simplify reward design? Train the study's runs "
        "(studies/exploration*.toml: the sparse ladder sparse-0.5/-1/-3 x lambda_e x target rule x seeds), "
        "then measure steps to first and to 90 % success, final success, state coverage and runaways, give "
        "a verdict per goal distance and overall, and write the figures and report.md into the study folder. "
        "Resumable: finished runs are skipped. See docs/exploration.md.",
    )
    add_options(p, ExploreOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.explore import explore
    from flightuq.workflows.options import ExploreOptions

    result = explore(options_from(args, ExploreOptions))
    return 1 if result.failed else 0
