"""`flightuq compare`: the same episodes on the kinematic and the JSBSim backend, open and closed loop.

Writes `compare.md` and `compare.json` (and, unless --no-record, `compare.rrd` with the tracks side by
side) into the run folder and prints the Markdown report.
"""

from __future__ import annotations

import argparse

from flightuq.commands import options

HELP = "fly the same episodes on both backends and report how they diverge"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help=HELP)
    options.add_scenario_option(p)
    options.add_controller_option(p)
    options.add_episodes_options(p, episodes=5, command="compare")
    options.add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.compare import CompareOptions, compare

    compare(
        CompareOptions(
            scenario=args.scenario,
            controller=args.controller,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            recording=options.recording_options(args),
        )
    )
    return 0
