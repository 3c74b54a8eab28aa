"""`flightuq` command line. Each subcommand lives in `flightuq/commands/<name>.py` with a `register()`.

User errors (`FlightUQError`, and argparse's own) print one line and exit with code 2, as does a write the
machine refuses (a full disk, a read-only folder); Ctrl-C exits with 130. A failed command removes the output
folders it made and left empty.
Building the parser imports no workflow: the command modules import theirs when they run, so `--help` and
the small commands start at once (`tools/bench_cli.py`; tests/test_cli_inputs.py checks torch, matplotlib and
rerun stay unloaded).
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from typing import Any, NoReturn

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
    "explore",
    "safety",
    "recording",
)


class Parser(argparse.ArgumentParser):
    """argparse, but an error is one line naming the option, then where to look (not the whole usage).
    Subcommand parsers are of this class too (add_subparsers passes the class on)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # A word starting with "-" and a digit is a value, not an option: `--bounds -1,1,0,3` as well as
        # `--seed -1` (Python 3.13's own rule; 3.11 took only a single number so).
        self._negative_number_matcher = re.compile(r"^-\.?\d")

    def error(self, message: str) -> NoReturn:
        # "argument --seed: -1: must be ..." -> "--seed -1: must be ...", as the workflows word theirs.
        message = re.sub(r"^argument ([^:]+): ", r"\1 ", message)
        message = message.replace("/--no-", " or --no-")  # BooleanOptionalAction's "--record/--no-record"
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")

    def parse_args(self, args: Any = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        # Left-over words are found by the top-level parser; name the command they were given to.
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            prog = f"{self.prog} {parsed.command}" if getattr(parsed, "command", None) else self.prog
            self.exit(2, f"{prog}: error: unrecognized arguments: {' '.join(extras)} (see `{prog} --help`)\n")
        return parsed


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser; with `only`, that command's and, for the others, a stub holding the line
    `flightuq --help` shows (their `HELP`), so a command builds no other command's options (deploy's and
    field's import the deployment and field code for their choices)."""
    from flightuq import __version__

    parser = Parser(
        prog="flightuq", description="Uncertainty-aware RL flight-control sandbox (kinematic + JSBSim)."
    )
    parser.add_argument("--version", action="version", version=f"flightuq {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMANDS:
        module = importlib.import_module(f"flightuq.commands.{name}")
        if only is None or name == only:
            module.register(sub)
        else:
            sub.add_parser(name, help=module.HELP)
    return parser


def _command(argv: list[str]) -> str:
    """The command `argv` names ("" for none: only top-level options such as --help and --version come
    before it)."""
    first = next((word for word in argv if not word.startswith("-")), "")
    return first if first in _COMMANDS else ""


def main(argv: list[str] | None = None) -> int:
    from flightuq.errors import FlightUQError

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=_command(argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, a bad option: argparse has printed what it had to say
        return e.code if isinstance(e.code, int) else 2
    from flightuq.workflows.common import no_empty_folders_on_error

    try:
        with no_empty_folders_on_error():
            return int(args.func(args) or 0)
    except FlightUQError as e:
        label = "error: " if e.exit_code == 2 else ""  # other codes report an outcome, not a mistake
        print(f"flightuq {args.command}: {label}{e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"flightuq {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        from flightuq.fileio import WRITE_ERRNOS

        if e.errno not in WRITE_ERRNOS:
            raise  # a bug, not the machine's disk or permissions
        where = f" {e.filename}" if e.filename else ""
        print(f"flightuq {args.command}: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
