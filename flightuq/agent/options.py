"""`flightuq train`'s configuration options, generated from the `TrainConfig` and `AgentConfig` fields.

Each field becomes one option: its flag (`config.flag_of`), type (from the annotation), help text and
default (from the field), and for fields with fixed values their choices as the metavar. Every option's
argparse default is `SUPPRESS`, so the parsed namespace holds exactly the options the user gave: a new run
applies them to the dataclass defaults, a resumed run to its saved config (where `Trainer` refuses the
ones a resume may not change). Boolean fields are switches that flip the field's default (`--fixed-entropy`,
`--no-progress`). Tuple fields take their values as separate words, comma-separated, or both (`--hidden 64 64`,
`--field-steps 100000,200000`). `--lr` sets the three learning rates at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Any

from flightuq.agent.config import AgentConfig, TrainConfig, flag_of
from flightuq.errors import ConfigError

LR_FIELDS = ("actor_lr", "critic_lr", "entropy_lr")


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """One option per config field (see the module docstring), and `--lr`."""
    for cls in (TrainConfig, AgentConfig):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name != "agent":
                parser.add_argument(
                    flag_of(f), dest=f.name, default=argparse.SUPPRESS, **_kind(f, hints[f.name])
                )
    lr = {getattr(AgentConfig(), name) for name in LR_FIELDS}
    parser.add_argument(
        "--lr",
        type=float,
        default=argparse.SUPPRESS,
        help=f"learning rate of actor, critics and entropy together (default: {', '.join(map(str, lr))})",
    )


def configure(args: argparse.Namespace) -> tuple[TrainConfig, Path, bool]:
    """(config, run folder, resuming?) for `flightuq train`'s parsed arguments (`args.out`, `args.resume`
    and the config options)."""
    if args.resume is None:
        config = apply_options(TrainConfig(), args)
        out = args.out or Path("runs") / f"{Path(config.scenario).stem}-seed{config.agent.seed}"
        return config, out, False
    path = args.resume / "config.json"
    if not path.is_file():
        raise ConfigError(f"--resume {args.resume}: not a run folder (no config.json)")
    saved = TrainConfig.from_dict(json.loads(path.read_text()))
    # Whether to draw a progress bar is this invocation's business, not the run's.
    return apply_options(dataclasses.replace(saved, progress=TrainConfig().progress), args), args.resume, True


def apply_options(config: TrainConfig, args: argparse.Namespace) -> TrainConfig:
    """`config` with the config options present in `args` put in."""
    given = vars(args)
    agent = {
        f.name: _value(f, given[f.name], AgentConfig)
        for f in dataclasses.fields(AgentConfig)
        if f.name in given
    }
    if "lr" in given:
        agent.update({name: given["lr"] for name in LR_FIELDS if name not in agent})
    train = {
        f.name: _value(f, given[f.name], TrainConfig)
        for f in dataclasses.fields(TrainConfig)
        if f.name in given and f.name != "agent"
    }
    return dataclasses.replace(config, **train, agent=dataclasses.replace(config.agent, **agent))


def _kind(f: dataclasses.Field, hint: Any) -> dict[str, Any]:
    """argparse keywords for field `f` of type `hint`."""
    if hint is bool:
        return {"action": "store_const", "const": not f.default, "help": f.metadata["help"]}
    kw: dict[str, Any] = {"help": f"{f.metadata['help']} (default: {_shown(f.default)})"}
    choices = f.metadata.get("choices")
    kw["metavar"] = "|".join(choices) if choices else flag_of(f)[2:].upper().replace("-", "_")
    if typing.get_origin(hint) is tuple:
        # Words, converted by `_value`: a bad one is then a one-line ConfigError, not argparse's usage text.
        return {**kw, "type": str, "nargs": "+"}
    if typing.get_origin(hint) in (typing.Union, types.UnionType):  # X | None
        hint = next(t for t in typing.get_args(hint) if t is not type(None))
    return {**kw, "type": hint}


def _value(f: dataclasses.Field, value: Any, cls: type) -> Any:
    """The field's value from its parsed option: tuple fields arrive as a list of words, each holding one
    or more comma-separated items of the tuple's element type."""
    hint = typing.get_type_hints(cls)[f.name]
    if typing.get_origin(hint) is not tuple:
        return value
    kind = typing.get_args(hint)[0]
    items = [item.strip() for word in value for item in str(word).split(",") if item.strip()]
    try:
        return tuple(kind(item) for item in items)
    except ValueError:
        raise ConfigError(
            f"{flag_of(f)}: must be {kind.__name__} values separated by commas or spaces "
            f"(got {' '.join(map(str, value))!r})"
        ) from None


def _shown(default: Any) -> str:
    if default is None or default == ():
        return "none"
    if isinstance(default, tuple):
        return " ".join(map(str, default))
    return str(default)
