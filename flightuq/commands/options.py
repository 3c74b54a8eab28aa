"""A command's options from its workflow's options dataclass (`flightuq.workflows.options`), and back.

`add_options(parser, Options)` adds one option per field declared with `option(...)`: its flag, argument
type, choices or action, help and default all come from the field. `options_from(args, Options)` builds
the dataclass from the parsed arguments (a field's `parse` turns the text given into its value). The
recording options are shared with `flightuq train`, whose config options come from `TrainConfig` /
`AgentConfig` instead (`flightuq.agent.options`).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
from collections.abc import Callable
from typing import Any

from flightuq.workflows.common import RecordingOptions

Adder = Callable[[argparse.ArgumentParser], None]


def workflow_command(
    name: str,
    help: str,
    options: str,
    workflow: str,
    *,
    description: str | None = None,
    before: dict[str, Adder] | None = None,
    after: Adder | None = None,
    given: Callable[[argparse.Namespace], dict[str, Any]] | None = None,
    status: Callable[[Any], int] | None = None,
) -> tuple[Callable[[argparse._SubParsersAction], None], Callable[[argparse.Namespace], int]]:
    """(register, run) of a command that calls `workflow` ("module:function") with its options dataclass
    `options` (a name in `flightuq.workflows.options`), both imported only when the command is built or run.
    `before` / `after` add the command's own options (in front of a field's, or last), `given(args)` sets
    fields from them, `status(result)` is the exit code (default 0)."""

    def register(sub: argparse._SubParsersAction) -> None:
        p = sub.add_parser(name, help=help, **({"description": description} if description else {}))
        add_options(p, _options_class(options), before)
        if after is not None:
            after(p)
        p.set_defaults(func=run)

    def run(args: argparse.Namespace) -> int:
        module, function = workflow.split(":")
        result = getattr(importlib.import_module(module), function)(
            options_from(args, _options_class(options), **(given(args) if given else {}))
        )
        return status(result) if status is not None else 0

    return register, run


def _options_class(name: str) -> type:
    from flightuq.workflows import options

    return getattr(options, name)


def add_options(
    p: argparse.ArgumentParser,
    cls: type,
    before: dict[str, Callable[[argparse.ArgumentParser], Any]] | None = None,
) -> None:
    """One option per field of the options dataclass `cls` that has a help (see the module docstring);
    `before[name](p)` adds a command's own options in front of field `name`'s."""
    for f in dataclasses.fields(cls):
        if before and f.name in before:
            before[f.name](p)
        m = f.metadata
        if m.get("recording"):
            add_recording_options(p, default=RecordingOptions().record)
            continue
        if "help" not in m:
            continue  # a setting for the Python API only
        default = _default(f)
        text = m["help"]() if callable(m["help"]) else m["help"]
        shown = m["shown"] or _shown
        kw: dict[str, Any] = {"help": text.replace("{default}", shown(default))}
        if m["type"] is not None:
            kw["type"] = m["type"]
        if m["choices"] is not None:
            kw["choices"] = m["choices"]
        if m["metavar"] is not None:
            kw["metavar"] = m["metavar"]
        if default is dataclasses.MISSING:  # a required field: a positional argument
            p.add_argument(f.name, **kw)
            continue
        action = m["action"]
        if action is not None:
            kw["action"] = argparse.BooleanOptionalAction if action == "boolean" else action
        flag = m["flag"] or "--" + f.name.replace("_", "-")
        p.add_argument(flag, dest=f.name, default=default, **kw)
        if m.get("was"):
            old, why = m["was"]
            hidden = {
                "nargs": "?",
                "help": argparse.SUPPRESS,
                "new": flag,
                "new_choices": m["choices"],
                "why": why,
            }
            p.add_argument(old, action=_Renamed, **hidden)


class _Renamed(argparse.Action):
    """A former spelling of an option: one error line naming the new one (and `why`, where the value
    given is none of the new option's)."""

    def __init__(self, *args: Any, new: str, new_choices: Any, why: str, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.new, self.new_choices, self.why = new, new_choices, why

    def __call__(self, parser: argparse.ArgumentParser, namespace: Any, value: Any, old: Any = None) -> None:
        if value is not None and (self.new_choices is None or value in self.new_choices):
            parser.error(f"{old} {value}: renamed; use {self.new} {value}")
        parser.error(f"{old}{'' if value is None else ' ' + value}: not an option here; {self.why}")


def options_from(args: argparse.Namespace, cls: type, **given: Any) -> Any:
    """`cls` from the parsed arguments of its options (and `given`, for fields the command sets itself)."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.metadata.get("recording"):
            values[f.name] = recording_options(args)
        elif "help" in f.metadata and f.name not in given:
            value = getattr(args, f.name)
            parse = f.metadata["parse"]
            values[f.name] = parse(value) if parse is not None and isinstance(value, str) else value
    return cls(**values, **given)


def _default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def _shown(default: Any) -> str:
    if isinstance(default, bool):
        return "on" if default else "off"
    if isinstance(default, float):
        return f"{default:g}"
    return str(default)


def add_recording_options(p: argparse.ArgumentParser, *, default: bool) -> None:
    """--record/--no-record, --rerun-connect [URL], --rerun-spawn (every command that records)."""
    p.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=default,
        help=f"write a Rerun recording (.rrd) into the run folder (default: {'on' if default else 'off'})",
    )
    p.add_argument(
        "--rerun-connect",
        nargs="?",
        const="default",
        default=None,
        metavar="URL",
        help="also stream live to a running Rerun viewer (default URL rerun+http://127.0.0.1:9876/proxy)",
    )
    p.add_argument("--rerun-spawn", action="store_true", help="start a Rerun viewer and stream to it")


def recording_options(args: argparse.Namespace) -> RecordingOptions:
    return RecordingOptions(record=args.record, connect=args.rerun_connect, spawn=args.rerun_spawn)
