"""Bad input on any command is one line naming the option and what is allowed, exit code 2, nothing written.

Each test covers a class of input over every command, found by walking the parser, so an option added later
is covered without a new test: numbers, seeds, paths, files the project reads, scenarios against the policy
that flies them. Also: the parser imports none of the heavy libraries.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w
from support.cli import actions, call, cases, flag, ident, one_line, parsers

from flightuq.arguments import Integer, Number, PathArg
from flightuq.cli import main


def test_no_option_takes_an_unchecked_number_or_path():
    """Every number and path goes through `flightuq.arguments` (bare int/float/Path would let -1, nan,
    1e3 or a file where a folder belongs through to a traceback)."""
    unchecked = [f"{' '.join(w)} {flag(a)}" for w, a in actions() if a.type in (int, float, Path)]
    assert not unchecked, unchecked


@pytest.mark.parametrize(("words", "action"), cases(Integer), ids=ident)
def test_every_integer_option_rejects_a_non_integer_and_a_too_small_one(
    words, action, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    bad = ["1e3", *([] if action.type.low is None else [str(action.type.low - 1)])]
    for value in bad:
        assert main(call(words, action, value)) == 2
        line = one_line(capsys)
        assert f"{flag(action)} {value}: must be" in line, line
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("words", "action"), cases(Number), ids=ident)
def test_every_float_option_rejects_nan_and_a_too_small_one(words, action, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    low = action.type.low
    bad = [
        "nan",
        "inf",
        "x",
        *([] if low is None else [f"{low - 1:g}"] + ([f"{low:g}"] if action.type.strict else [])),
    ]
    for value in bad:
        assert main(call(words, action, value)) == 2
        line = one_line(capsys)
        assert f"{flag(action)} {value}: must be a finite number" in line, line
    assert not list(tmp_path.iterdir())


def seed_commands() -> list[list[str]]:
    return [
        words for words, parser in parsers() if any("--seed" in a.option_strings for a in parser._actions)
    ]


def test_every_command_with_a_seed_has_one():
    assert {w[0] for w in seed_commands()} >= {"fly", "evaluate", "deploy", "compare", "demo", "train"}


@pytest.mark.parametrize("words", seed_commands(), ids=ident)
def test_a_negative_seed_is_one_line_on_every_command(words, capsys, tmp_path, monkeypatch):
    """Gymnasium and numpy take non-negative seeds only; train's seed is a config field (checked there)."""
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    positional = [str(run)] if words[0] in ("evaluate", "deploy", "field") else []
    assert main([*words, *positional, "--seed", "-1", "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys)
    assert "--seed" in line and "-1" in line and (">= 0" in line or "at least 0" in line), line
    assert not (tmp_path / "out").exists() and not list(run.iterdir())


@pytest.mark.parametrize("kind", ["file-in", "folder-in", "folder-out"])
def test_a_device_is_named_for_what_it_is(kind):
    with pytest.raises(
        argparse.ArgumentTypeError, match=r"^/dev/null: is neither a file nor a folder; allowed: a "
    ):
        PathArg(kind)("/dev/null")


@pytest.mark.parametrize(("words", "action"), cases(PathArg), ids=ident)
def test_every_path_is_checked_for_what_it_must_be(words, action, capsys, tmp_path):
    a_file = tmp_path / "a-file.txt"
    a_file.write_text("not a folder\n")
    wrong, problem = {
        "folder-out": (a_file, "is a file"),
        "file-out": (tmp_path, "is a folder"),
        "folder-in": (tmp_path / "missing", "no such"),
        "file-in": (tmp_path / "missing.toml", "no such file"),
    }[action.type.kind]
    assert main(call(words, action, str(wrong))) == 2
    line = one_line(capsys)
    assert f"{flag(action)} {wrong}: {problem}" in line, line
    assert sorted(tmp_path.iterdir()) == [a_file]


def test_an_argparse_error_is_one_line_and_says_where_to_look(capsys):
    assert main(["train", "--steps", "1e3"]) == 2
    assert one_line(capsys) == (
        "flightuq train: error: --steps 1e3: must be an integer in digits, e.g. 1000 (see `flightuq train --help`)"
    )
    assert main(["fly", "--no-such-option"]) == 2
    assert "unrecognized arguments: --no-such-option (see `flightuq fly --help`)" in one_line(capsys)


def test_version_and_help_exit_0(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("flightuq 0.")
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in ("demo", "deploy", "field", "sweep", "recording"))


def test_lr_is_checked_as_lr(capsys):
    assert main(["train", "--lr", "nan"]) == 2
    assert "--lr nan: must be a finite number > 0" in one_line(capsys)


def test_the_parser_imports_no_torch_matplotlib_or_rerun():
    code = (
        "import sys\n"
        "from flightuq.cli import build_parser, main\n"
        "build_parser()\n"
        "main(['scenario', 'list'])\n"
        "print(sorted(m for m in ('torch', 'matplotlib', 'rerun') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"


# ---------------------------------------------------------------------------------------------------------
# Files the project reads, and scenarios against the policy


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A tiny trained run on the paper scenario (one detector: observations of 8 values)."""
    out = tmp_path_factory.mktemp("runs") / "run"
    args = ["train", "--steps", "600", "--ensemble", "2", "--hidden", "8", "--learning-starts", "200"]
    args += ["--checkpoint-every", "300", "--num-envs", "2", "--no-progress", "--out", str(out)]
    assert main(args) == 0
    return out


def test_a_corrupt_run_config_is_one_line(run, tmp_path, capsys):
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text('{"total_steps": 3000,')
    assert main(["train", "--resume", str(broken), "--no-progress"]) == 2
    assert f"{broken / 'config.json'}: not valid JSON" in one_line(capsys)
    (broken / "config.json").write_bytes(b"\xff\xfe{}")
    assert main(["train", "--resume", str(broken), "--no-progress"]) == 2
    assert f"{broken / 'config.json'}: not UTF-8 text" in one_line(capsys)
    (broken / "config.json").write_text('{"agent": 5}')
    assert main(["train", "--resume", str(broken), "--no-progress"]) == 2
    assert "not a flightuq run config" in one_line(capsys)
    assert sorted(p.name for p in broken.iterdir()) == ["config.json"]


def test_a_sweep_config_that_is_not_utf8_is_one_line(tmp_path, capsys):
    config = tmp_path / "sweep.toml"
    config.write_bytes(b"[train]\ntotal_steps = 10\n# \xe9t\xe9\n")
    assert main(["sweep", str(config), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert f"{config}: not UTF-8 text" in one_line(capsys)
    assert not (tmp_path / "out").exists()


def wind_scenario(tmp_path: Path) -> Path:
    from flightuq.scenario import load_scenario

    data = load_scenario("paper").to_dict()
    data["name"] = "paper-observing-wind"
    data.setdefault("observation", {})["wind"] = True
    path = tmp_path / "paper-observing-wind.toml"
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.mark.parametrize(
    "command",
    [
        ["fly", "--controller", "{run}"],
        ["evaluate", "{run}"],
        ["compare", "--controller", "{run}"],
        ["deploy", "{run}"],
        ["field", "{run}"],
        ["demo", "--controller", "{run}", "--no-jsbsim", "--no-deploy"],
    ],
    ids=lambda c: c[0],
)
def test_every_command_checks_the_scenario_against_the_policy(run, tmp_path, capsys, command):
    """gauntlet has two detectors (11 values); a wind-observing paper has the same detectors but 10 values."""
    out = tmp_path / "out"
    args = [word.format(run=run) for word in command] + (
        [] if command[0] == "evaluate" else ["--out", str(out)]
    )
    before = sorted(p.relative_to(run) for p in run.rglob("*"))
    for scenario, observed in (
        ("gauntlet", "11 values (2 detectors)"),
        (str(wind_scenario(tmp_path)), "wind"),
    ):
        assert main([*args, "--scenario", scenario]) == 2
        line = one_line(capsys)
        assert "--scenario " in line and observed in line and "takes 8 values (1 detector)" in line, line
        assert not out.exists()
    assert sorted(p.relative_to(run) for p in run.rglob("*")) == before


def test_a_run_without_its_final_model_says_which_checkpoint_flies(run, tmp_path, capsys):
    import shutil

    partial = tmp_path / "partial"
    shutil.copytree(run, partial)
    (partial / "model.safetensors").unlink()
    assert main(["evaluate", str(partial), "--episodes", "2", "--no-record"]) == 0
    err = capsys.readouterr().err
    assert "no model.safetensors (training did not finish); using checkpoint checkpoints/step_" in err


def test_resume_with_steps_already_done_is_refused_and_changes_nothing(run, capsys):
    files = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert main(["train", "--resume", str(run), "--steps", "300", "--no-progress"]) == 2
    assert "--steps 300: " in one_line(capsys)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == files


def test_a_start_interrupted_before_its_first_checkpoint_can_start_again(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text(json.dumps({"total_steps": 400}))
    (out / "checkpoints").mkdir()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 2
    assert f"`flightuq train --out {out}` (with its options) starts it again" in one_line(capsys)
    args = ["train", "--steps", "300", "--ensemble", "2", "--hidden", "8", "--learning-starts", "100"]
    assert main([*args, "--num-envs", "2", "--no-progress", "--out", str(out)]) == 0
    assert (out / "model.safetensors").is_file()
