"""`flightuq explore [--scale quick|full] [--out DIR] [--report-only DIR]`: the exploration study (issue 23)."""

from __future__ import annotations

import argparse

from flightuq.commands.sweep import add_backend_options
from flightuq.commands.types import IN_FOLDER, OUT_FOLDER

HELP = "run the exploration study (sparse rewards x lambda_e: sweep + verdicts + report.md), or rebuild its report"
SCALES = ("quick", "full")  # flightuq.workflows.explore.SCALES' keys (not imported: the parser stays light)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "explore",
        help=HELP,
        description="Does the epistemic bonus simplify reward design? Train the study's runs "
        "(studies/exploration*.toml: the sparse ladder sparse-0.5/-1/-3 x lambda_e x target rule x seeds), "
        "then measure steps to first and to 90 % success, final success, state coverage and runaways, give "
        "a verdict per goal distance and overall, and write the figures and report.md into the study folder. "
        "Resumable: finished runs are skipped. See docs/exploration.md.",
    )
    p.add_argument(
        "--scale",
        default="quick",
        help=f"{' or '.join(SCALES)} (quick: <= 15 min on 2 cores, a pipeline check; full: 54 runs), or a "
        "study .toml (default: quick)",
    )
    p.add_argument("--out", type=OUT_FOLDER, default=None, help="study folder (default runs/explore-<scale>)")
    p.add_argument(
        "--report-only",
        type=IN_FOLDER,
        default=None,
        metavar="DIR",
        help="only rebuild measures, figures and report from the finished study folder DIR, into --out or DIR",
    )
    add_backend_options(p)
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.explore import ExploreOptions, explore

    result = explore(
        ExploreOptions(
            scale=args.scale,
            out=args.out,
            report_only=args.report_only,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            cpus_per_run=args.cpus_per_run,
            progress=args.progress,
        )
    )
    return 1 if result.failed else 0
