"""`flightuq scenario check FILE|NAME` validates a scenario and prints it resolved (and, on stderr, what is allowed
but probably not meant); `scenario list` names the bundled."""

from __future__ import annotations

import argparse
import sys

import tomli_w

from flightuq.scenario import bundled_scenarios, load_scenario

HELP = "check or list scenario files"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help=HELP)
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    check = actions.add_parser("check", help="validate a scenario and print every key, defaults filled in")
    check.add_argument("scenario", help="bundled name (e.g. paper) or path to a .toml file")
    check.set_defaults(func=_check)
    listing = actions.add_parser("list", help="list the bundled scenarios")
    listing.set_defaults(func=_list)


def _check(args: argparse.Namespace) -> int:
    from flightuq.scenario_warnings import scenario_warnings  # numpy and pyproj: not at start-up

    scenario = load_scenario(args.scenario)
    print(f"# {scenario.source}: valid")
    for warning in scenario_warnings(scenario):
        print(f"flightuq scenario: warning: {scenario.source}: {warning}", file=sys.stderr)
    print(tomli_w.dumps(scenario.to_dict()), end="")
    return 0


def _list(args: argparse.Namespace) -> int:
    for name in bundled_scenarios():
        print(f"{name}\t{load_scenario(name).description}")
    return 0
