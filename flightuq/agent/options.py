"""`flightuq train`'s configuration options, generated from the `TrainConfig` and `AgentConfig` fields.

Each field becomes one option: its flag (`config.flag_of`), type (from the annotation), help text and
default (from the field), and for fields with fixed values their choices as the metavar. Every option's
argparse default is `SUPPRESS`, so the parsed namespace holds exactly the options the user gave: a new run
applies them to the dataclass defaults, a resumed run to its saved config (where `Trainer` refuses the
ones a resume may not change). Boolean fields are switches that flip the field's default (`--fixed-entropy`,
`--no-progress`). Tuple fields take their values as separate words, comma-separated, or both (`--hidden 64 64`,
`--field-steps 100000,200000`). `--lr` sets the three learning rates at once; `--actor-lr`, `--critic-lr` or
`--entropy-lr` given with it wins for its own rate. `--backend` given alone sets `--env` to its id, `--env` given alone sets the
backend (both given must agree). Numbers are parsed by `flightuq.arguments` (an integer
in digits, a finite float); their ranges are the config's `validate`, which `Trainer` runs before it writes.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from pathlib import Path
from typing import Any

from flightuq.agent.config import AgentConfig, TrainConfig, flag_of, with_backend
from flightuq.arguments import Integer, Number
from flightuq.errors import ConfigError
from flightuq.fileio import read_json
from flightuq.run_files import CONFIG_FILE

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
        type=Number(0.0, strict=True),
        default=argparse.SUPPRESS,
        help="learning rate of actor, critics and entropy together; --actor-lr, --critic-lr or --entropy-lr "
        f"given with it wins for its own (default: {', '.join(map(str, lr))})",
    )


def configure(args: argparse.Namespace) -> tuple[TrainConfig, Path, bool]:
    """(config, run folder, resuming?) for `flightuq train`'s parsed arguments (`args.out`, `args.resume`
    and the config options)."""
    if args.resume is None:
        config = with_parent_shape(apply_options(TrainConfig(), args), given=set(vars(args)))
        out = args.out or Path("runs") / f"{Path(config.scenario).stem}-seed{config.agent.seed}"
        return config, out, False
    if args.out is not None and Path(args.out) != Path(args.resume):
        raise ConfigError(f"--out {args.out}: a resumed run stays in its folder; give --resume RUN alone")
    path = args.resume / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"--resume {args.resume}: not a run folder (no {CONFIG_FILE})")
    saved = read_config(path)
    # Whether to draw a progress bar is this invocation's business, not the run's.
    config = apply_options(dataclasses.replace(saved, progress=TrainConfig().progress), args)
    return config, args.resume, True


def with_parent_shape(config: TrainConfig, given: set[str]) -> TrainConfig:
    """With --init-from RUN: the networks' shape (ensemble size, hidden sizes) of RUN's config where
    --ensemble or --hidden is not given (a value given that differs is the trainer's one-line refusal). A
    parent without a readable config.json is left to the trainer to refuse."""
    if config.init_from is None:
        return config
    path = Path(config.init_from) / CONFIG_FILE
    if not path.is_file():
        return config
    try:
        parent = read_config(path).agent
    except ConfigError:
        return config
    shape = {name: getattr(parent, name) for name in ("ensemble_size", "hidden_sizes") if name not in given}
    return dataclasses.replace(config, agent=dataclasses.replace(config.agent, **shape))


def read_config(path: Path) -> TrainConfig:
    """A run folder's config.json; ConfigError naming the file for anything unreadable or malformed."""
    data = read_json(path)
    try:
        if not isinstance(data, dict):
            raise TypeError(f"a JSON object, not {type(data).__name__}")
        return TrainConfig.from_dict(data)
    except (TypeError, ValueError, AttributeError) as e:
        if isinstance(e, ConfigError):
            raise ConfigError(f"{path}: {e}") from None
        raise ConfigError(f"{path}: not a flightuq run config ({e})") from None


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
    config = dataclasses.replace(config, **train, agent=dataclasses.replace(config.agent, **agent))
    return with_backend(config, set(train))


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
    return {**kw, "type": {int: Integer(), float: Number()}.get(hint, hint)}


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
