"""`flightuq reproduce [--scale quick|paper] [--out DIR] [--report-only DIR]`: the paper's study, end to end."""

from __future__ import annotations

import argparse

from flightuq.commands.sweep import add_backend_options
from flightuq.commands.types import IN_FOLDER, OUT_FOLDER
from flightuq.workflows.reproduce import SCALES

HELP = "run the paper's study (sweep + figures + report.md), or rebuild its report"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help=HELP,
        description="Train the study's runs (studies/<scale>.toml: the four agents over seeds, lambda_e = 1, "
        "an extended grid), then write Figures 1-3, a Rerun recording and report.md with a verdict per "
        "finding into <out>/report. See docs/study.md.",
    )
    p.add_argument(
        "--scale",
        default="quick",
        help=f"{' or '.join(SCALES)} (quick: <= 15 min on 2 cores; paper: the full design), or a study .toml "
        "(default: quick)",
    )
    p.add_argument("--out", type=OUT_FOLDER, default=None, help="sweep folder (default runs/study-<name>)")
    p.add_argument(
        "--report-only",
        type=IN_FOLDER,
        default=None,
        metavar="DIR",
        help="only rebuild figures and report from the finished sweep (or folder of run folders) DIR, into "
        "--out or DIR/report",
    )
    add_backend_options(p)
    p.add_argument("--no-deploy", dest="deploy", action="store_false", help="skip finding 6's deployment")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.reproduce import ReproduceOptions, reproduce

    reproduce(
        ReproduceOptions(
            scale=args.scale,
            out=args.out,
            report_only=args.report_only,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            cpus_per_run=args.cpus_per_run,
            progress=args.progress,
            deploy=args.deploy,
        )
    )
    return 0
