"""`flightuq train`'s options are the config dataclasses' fields: one flag each, the field's own default and
help, each flag sets its field and nothing else; a resume starts from the run's saved config."""

from __future__ import annotations

import argparse
import dataclasses
import json
import types
import typing
from pathlib import Path

import pytest

from flightuq.agent.config import AgentConfig, TrainConfig, flag_of
from flightuq.agent.options import LR_FIELDS, configure
from flightuq.cli import build_parser


def train_parser() -> argparse.ArgumentParser:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["train"]


def parse(*argv: str) -> tuple[TrainConfig, Path, bool]:
    return configure(build_parser().parse_args(["train", *argv]))


def config_fields():
    for cls in (TrainConfig, AgentConfig):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.name != "agent":
                yield cls, f, hints[f.name]


def other_value(f: dataclasses.Field, hint) -> tuple[list[str], object]:
    """Command-line words that set field f to a value other than its default, and that value."""
    flag, default = flag_of(f), f.default
    if hint is bool:
        return [flag], not default
    if f.metadata.get("choices"):
        value = next(c for c in f.metadata["choices"] if c != default)
        return [flag, value], value
    if typing.get_origin(hint) is tuple:
        return [flag, "7", "9"], (7, 9)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):  # X | None
        hint = next(t for t in typing.get_args(hint) if t is not type(None))
        if hint is int and default is None:
            return [flag, "2"], 2
    if hint is int:
        return [flag, str(default + 3)], default + 3
    if hint is str:
        return [flag, "other"], "other"
    return [flag, "0.625"], 0.625  # float and float | None


def field_value(config: TrainConfig, cls: type, name: str):
    return getattr(config if cls is TrainConfig else config.agent, name)


def test_no_options_give_the_dataclass_defaults():
    config, out, resuming = parse()
    assert config == TrainConfig() and out == Path("runs/paper-seed0") and not resuming


@pytest.mark.parametrize(("cls", "f", "hint"), list(config_fields()), ids=lambda x: getattr(x, "name", "-"))
def test_each_field_has_one_flag_that_sets_it_alone(cls, f, hint):
    words, value = other_value(f, hint)
    config, _, _ = parse(*words)
    assert field_value(config, cls, f.name) == value
    reset = dataclasses.replace(config, **({f.name: f.default} if cls is TrainConfig else {}))
    if cls is AgentConfig:
        reset = dataclasses.replace(reset, agent=dataclasses.replace(config.agent, **{f.name: f.default}))
    assert reset == TrainConfig()  # nothing else changed


def test_help_and_defaults_are_written_once_in_the_dataclasses():
    actions = {a.dest: a for a in train_parser()._actions}
    for _, f, _ in config_fields():
        action = actions[f.name]
        assert action.option_strings == [flag_of(f)]
        assert action.default is argparse.SUPPRESS  # the default comes from the dataclass
        assert action.help.startswith(f.metadata["help"])
    assert "(default: 0.02)" in actions["tau"].help and "(default: 256 256)" in actions["hidden_sizes"].help


def test_lr_sets_every_learning_rate_unless_one_is_given():
    config, _, _ = parse("--lr", "1e-3")
    assert [getattr(config.agent, n) for n in LR_FIELDS] == [1e-3] * 3
    config, _, _ = parse("--lr", "1e-3", "--critic-lr", "5e-4")
    assert (config.agent.actor_lr, config.agent.critic_lr, config.agent.entropy_lr) == (1e-3, 5e-4, 1e-3)


def test_the_flags_users_type_keep_their_meaning(tmp_path):
    config, out, _ = parse(
        "--steps", "5000", "--ensemble", "3", "--hidden", "64", "64", "--fixed-entropy", "--no-progress",
        "--threads", "2", "--env", "CartPole-v1", "--checkpoint-every", "500", "--log-every", "250",
        "--eval-every", "1000", "--entropy-coef", "0.5", "--scenario", "gauntlet", "--seed", "4",
    )  # fmt: skip
    assert (config.total_steps, config.agent.ensemble_size, config.agent.hidden_sizes) == (5000, 3, (64, 64))
    assert not config.agent.autotune_entropy and not config.progress and config.agent.torch_threads == 2
    assert (config.env_id, config.checkpoint_interval, config.log_interval, config.eval_interval) == (
        "CartPole-v1",
        500,
        250,
        1000,
    )
    assert config.agent.initial_entropy_coef == 0.5 and out == Path("runs/gauntlet-seed4")


def test_resume_starts_from_the_saved_config(tmp_path):
    saved = TrainConfig(total_steps=3000, progress=False, agent=AgentConfig(ensemble_size=3, seed=5))
    (tmp_path / "config.json").write_text(json.dumps(saved.to_dict()))
    config, out, resuming = parse("--resume", str(tmp_path), "--steps", "6000", "--buffer-capacity", "5000")
    assert resuming and out == tmp_path
    # The budget and buffer from the command line, the progress bar this invocation's, the rest the run's.
    expected = dataclasses.replace(
        saved, total_steps=6000, progress=True, agent=dataclasses.replace(saved.agent, buffer_capacity=5000)
    )
    assert config == expected
