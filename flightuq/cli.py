"""`flightuq` command line. Each subcommand lives in `flightuq/commands/<name>.py` with a `register()`.

User errors (`FlightUQError`) print one line and exit with code 2; Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Module per subcommand; each defines register(subparsers) which adds a parser with set_defaults(func=...).
_COMMANDS = (
    "demo",
    "fly",
    "scenario",
    "train",
    "evaluate",
    "compare",
    "deploy",
    "field",
    "sweep",
    "reproduce",
    "recording",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightuq", description="Uncertainty-aware RL flight-control sandbox (kinematic + JSBSim)."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMANDS:
        try:
            module = importlib.import_module(f"flightuq.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"flightuq.commands.{name}":
                continue  # not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from flightuq.errors import FlightUQError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlightUQError as e:
        print(f"flightuq {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flightuq {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
