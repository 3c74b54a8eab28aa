"""Walking the command line: every command's parser and options, for tests that cover a class of input on
every command (an option added later is covered without a new test)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import pytest

from flightuq.cli import build_parser


def parsers() -> Iterator[tuple[list[str], argparse.ArgumentParser]]:
    """(the words that select it, parser) for every command and sub-action."""

    def walk(
        words: list[str], parser: argparse.ArgumentParser
    ) -> Iterator[tuple[list[str], argparse.ArgumentParser]]:
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            yield words, parser
        for sub in subs:
            for name, child in sub.choices.items():
                yield from walk([*words, name], child)

    yield from walk([], build_parser())


def actions() -> Iterator[tuple[list[str], argparse.Action]]:
    for words, parser in parsers():
        for action in parser._actions:
            if action.type is not None:
                yield words, action


def flag(action: argparse.Action) -> str:
    return action.option_strings[0] if action.option_strings else action.metavar or action.dest


def cases(kind: type) -> list[tuple[list[str], argparse.Action]]:
    return [(w, a) for w, a in actions() if isinstance(a.type, kind)]


def ident(value: object) -> str:
    if isinstance(value, list):
        return "-".join(value)
    return flag(value) if isinstance(value, argparse.Action) else str(value)


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def call(words: list[str], action: argparse.Action, value: str) -> list[str]:
    return [*words, *action.option_strings[:1], value]


def train_tiny_run(out: Path, scenario: str = "paper") -> Path:
    """A tiny trained run (600 steps, 2 critics of 8 units) with its model and replay buffer."""
    from flightuq.cli import main

    args = ["train", "--steps", "600", "--ensemble", "2", "--hidden", "8", "--learning-starts", "200"]
    args += ["--checkpoint-every", "300", "--num-envs", "2", "--no-progress", "--scenario", scenario]
    assert main([*args, "--out", str(out)]) == 0
    return out
