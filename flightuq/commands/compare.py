"""`flightuq compare`: the same episodes on the kinematic and the JSBSim backend, open and closed loop.

Writes `compare.md` and `compare.json` (and, unless --no-record, `compare.rrd` with the tracks side by
side) into the run folder and prints the Markdown report.
"""

from __future__ import annotations

import argparse

from flightuq.commands.options import add_options, options_from

HELP = "fly the same episodes on both backends and report how they diverge"


def register(sub: argparse._SubParsersAction) -> None:
    from flightuq.workflows.options import CompareOptions

    p = sub.add_parser("compare", help=HELP)
    add_options(p, CompareOptions)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.compare import compare
    from flightuq.workflows.options import CompareOptions

    compare(options_from(args, CompareOptions))
    return 0
