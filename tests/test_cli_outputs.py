"""Where commands write: an output that cannot be written is one line before any work, a write the machine
refuses (a full disk) is one line with no half file, and a refused command leaves no empty folder behind.
Each class over every command, found by walking the parser as tests/test_cli_inputs.py does."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest
from support.cli import cases, flag, ident, one_line, parsers, train_tiny_run

from flightuq.arguments import PathArg, unwritable
from flightuq.cli import main
from flightuq.errors import ConfigError

PROC = Path("/proc")
needs_proc = pytest.mark.skipif(not PROC.is_dir(), reason="needs Linux's /proc (a folder no one can write)")
OUTPUTS = [(w, a) for w, a in cases(PathArg) if a.type.kind in ("folder-out", "file-out")]
RUN_COMMANDS = ("evaluate", "deploy", "field")  # the ones that take RUN first


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    return train_tiny_run(tmp_path_factory.mktemp("runs") / "run")


def snapshot(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@needs_proc
def test_every_output_option_is_refused_where_nothing_can_be_written(capsys):
    assert {w[0] for w, _ in OUTPUTS} >= {"fly", "compare", "deploy", "field", "evaluate", "train", "demo"}
    for words, action in OUTPUTS:
        target = "/proc/flightuq-out" if action.type.kind == "folder-out" else "/proc/flightuq-out.json"
        assert main([*words, flag(action), target]) == 2, words
        line = one_line(capsys)
        assert f"{flag(action)} {target}: cannot be written (/proc: " in line, line
        assert "allowed: a folder this user can write" in line


def test_the_write_check_leaves_nothing_behind(tmp_path):
    assert unwritable(tmp_path / "new" / "deeper") is None
    assert unwritable(tmp_path) is None
    assert list(tmp_path.iterdir()) == []


def test_a_read_only_folder_is_refused_by_the_write_check(tmp_path, monkeypatch):
    """Where the tests run as root a chmod does not stop writes: the check's own mkdir is refused instead."""
    import flightuq.arguments

    def refuse(dir: str, prefix: str) -> str:
        raise PermissionError(errno.EACCES, "Permission denied", dir)

    monkeypatch.setattr(flightuq.arguments.tempfile, "mkdtemp", refuse)
    with pytest.raises(
        Exception, match=rf"^{tmp_path / 'out'}: cannot be written \({tmp_path}: Permission denied\)"
    ):
        PathArg("folder-out")(str(tmp_path / "out"))


@needs_proc
@pytest.mark.parametrize("normalise", ["z", "minmax"])
def test_deploy_into_an_unwritable_folder_changes_nothing_in_the_run(run, normalise):
    """Through the Python API too: the output is checked before RUN/normalisation.json is computed."""
    from flightuq.workflows.deploy import DeployOptions, deploy

    before = snapshot(run)
    with pytest.raises(ConfigError, match=r"^--out /proc/flightuq-deploy: cannot be written"):
        deploy(DeployOptions(run=run, normalise=normalise, episodes=1, out=Path("/proc/flightuq-deploy")))
    assert snapshot(run) == before
    assert not (run / "normalisation.json").exists()


def test_a_full_disk_is_one_line_and_leaves_no_half_file(tmp_path, capsys, monkeypatch):
    import flightuq.fileio

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(flightuq.fileio.os, "fsync", full)
    out = tmp_path / "fly"
    assert main(["fly", "--episodes", "1", "--no-record", "--out", str(out)]) == 2
    assert one_line(capsys) == (
        f"flightuq fly: error: cannot write {out / 'outcomes.json'}: No space left on device"
    )
    assert not out.exists()  # its only file was not written, so the empty folder went too


# ---------------------------------------------------------------------------------------------------------
# Refused commands leave no empty output folder


def recording_commands() -> list[list[str]]:
    return [w for w, p in parsers() if any("--rerun-connect" in a.option_strings for a in p._actions)]


def test_every_recording_command_is_walked():
    assert {w[0] for w in recording_commands()} >= {"fly", "compare", "deploy", "field", "evaluate", "demo"}


@pytest.mark.parametrize("words", recording_commands(), ids=ident)
@pytest.mark.parametrize(
    ("given", "env", "said"),
    [
        (["--rerun-connect", "notaurl:xx"], {}, "--rerun-connect: 'notaurl:xx' is not a Rerun viewer URL"),
        (
            ["--rerun-connect", "127.0.0.1:1"],
            {},
            "--rerun-connect: no Rerun viewer at rerun+http://127.0.0.1:1",
        ),
        ([], {"FLIGHTUQ_RECORDER_PROCESS": "sometimes"}, "FLIGHTUQ_RECORDER_PROCESS='sometimes': allowed"),
    ],
    ids=["bad-url", "no-viewer", "bad-env"],
)
def test_a_refused_recording_leaves_no_folder(words, given, env, said, run, tmp_path, capsys, monkeypatch):
    if words[0] == "train":
        pytest.skip("train's output folder is the run folder: tests/test_agent_* cover it")
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    out = tmp_path / "out" / "deeper"
    positional = [str(run)] if words[0] in RUN_COMMANDS else []
    if words[0] == "demo":  # checked before it trains; should that break, the test is not to train
        positional = ["--controller", "baseline", "--no-jsbsim", "--no-deploy"]
    where = [] if words[0] == "evaluate" else ["--out", str(out)]
    before = snapshot(run)
    short = {"field": ["--grid", "4x4", "--headings", "1"], "safety": ["--scale", "quick"]}
    assert main([*words, *positional, *given, *where, *short.get(words[0], ["--episodes", "1"])]) == 2
    assert said in one_line(capsys)
    assert not (tmp_path / "out").exists()
    assert snapshot(run) == before


def test_a_folder_made_by_a_command_that_then_fails_is_removed_but_not_a_given_one(tmp_path):
    from flightuq.workflows.common import no_empty_folders_on_error, run_folder

    (tmp_path / "kept").mkdir()
    with pytest.raises(ConfigError), no_empty_folders_on_error():
        made = run_folder(tmp_path / "a" / "b", "fly")
        run_folder(tmp_path / "kept", "fly")
        written = run_folder(tmp_path / "c", "fly")
        (written / "outcomes.json").write_text("{}")
        raise ConfigError("refused after making its folders")
    assert not made.exists() and not (tmp_path / "a").exists()
    assert (tmp_path / "kept").is_dir() and (written / "outcomes.json").is_file()
    with no_empty_folders_on_error():  # a command that succeeds keeps even an empty folder
        run_folder(tmp_path / "empty", "fly")
    assert (tmp_path / "empty").is_dir()


# ---------------------------------------------------------------------------------------------------------
# A run's policy flies the run's own scenario; deploy folders are keyed by the resolved scenario


@pytest.fixture(scope="module")
def north_run(tmp_path_factory) -> Path:
    """A run trained on paper-north (the same observation as paper, another start)."""
    return train_tiny_run(tmp_path_factory.mktemp("runs") / "north", "paper-north")


@pytest.mark.parametrize("command", ["fly", "compare"])
def test_a_runs_policy_flies_its_own_scenario_unless_told(north_run, tmp_path, command):
    report = "outcomes.json" if command == "fly" else "compare.json"
    cases = [([], "paper-north"), (["--scenario", "paper"], "paper")]
    for given, flown in cases if command == "fly" else cases[:1]:  # compare flies JSBSim: once is enough
        out = tmp_path / f"{command}-{flown}"
        args = [command, "--controller", str(north_run), "--episodes", "1", "--no-record", "--out", str(out)]
        assert main([*args, *given]) == 0
        assert json.loads((out / report).read_text())["scenario"] == flown


@pytest.mark.parametrize("checkpoint", ["model.safetensors", "checkpoints/step_0000000300.safetensors"])
def test_fly_takes_a_checkpoint_file_as_its_help_says(north_run, tmp_path, checkpoint):
    out = tmp_path / "fly"
    args = ["fly", "--controller", str(north_run / checkpoint), "--episodes", "1", "--no-record"]
    assert main([*args, "--out", str(out)]) == 0
    assert json.loads((out / "outcomes.json").read_text())["scenario"] == "paper-north"


def test_fly_refuses_a_file_that_is_not_a_checkpoint(north_run, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["fly", "--controller", str(north_run / "config.json"), "--no-record"]) == 2
    assert "config.json: is a file but not a checkpoint; allowed: baseline" in one_line(capsys)


def test_two_versions_of_a_scenario_under_one_name_deploy_into_two_folders(run, tmp_path):
    import tomli_w

    from flightuq.deployment.normalisation_file import scenario_key
    from flightuq.scenario import load_scenario

    folders = []
    for version, range_m in enumerate((10_000.0, 12_000.0)):
        data = load_scenario("paper").to_dict()
        data["detectors"][0]["range_m"] = range_m
        path = tmp_path / f"v{version}" / "mine.toml"  # the same file name, hence the same scenario name
        path.parent.mkdir()
        path.write_text(tomli_w.dumps({**data, "name": "mine"}))
        assert main(["deploy", str(run), "--scenario", str(path), "--episodes", "1", "--no-record"]) == 0
        (folder,) = [p for p in (run / "deploy").iterdir() if p not in folders]
        folders.append(folder)
        report = json.loads((folder / "deploy.json").read_text())
        expected = scenario_key(load_scenario(path))
        assert folder.name.startswith(f"{expected}-kinematic-seed0-")
        assert report["scenario"] == "mine" and report["scenario_key"] == expected
        assert report["scenario_resolved"]["detectors"][0]["range_m"] == range_m
    assert folders[0].name != folders[1].name
