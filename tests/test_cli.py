"""The command line: fly writes its outputs; user errors are one line and exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from flightuq.cli import main


def _cli(*args: str, cwd=None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "flightuq.cli", *args], capture_output=True, text=True, cwd=cwd
    )


def test_fly_prints_table_and_writes_outcomes_and_recording(tmp_path):
    out = tmp_path / "run"
    assert main(["fly", "--episodes", "2", "--seed", "3", "--out", str(out)]) == 0
    report = json.loads((out / "outcomes.json").read_text())
    assert report["episodes"] == 2 and report["success_rate"] == 1.0
    assert [e["seed"] for e in report["episodes_detail"]] == [3, 4]
    from support.readback import Recording

    rec = Recording(out / "episodes.rrd")
    assert any("track" in e for e in rec.entities())


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["fly", "--scenario", "nowhere"], "nowhere: unknown scenario; bundled ones are"),
        (["fly", "--episodes", "0"], "--episodes 0: must be at least 1"),
        (
            ["fly", "--controller", "no/such/run"],
            "--controller no/such/run: not one of baseline, hold-heading and no such run folder or checkpoint",
        ),
        (["scenario", "check", "missing.toml"], "missing.toml: no such scenario file"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(tmp_path, args, message):
    res = _cli(*args, "--out", str(tmp_path / "o")) if args[0] == "fly" else _cli(*args)
    assert res.returncode == 2
    assert message in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr


def test_demo_trains_evaluates_and_records_uncertainty(tmp_path):
    """The main job end to end on a tiny budget: a trained run, its evaluation, recordings with u_e/u_a."""
    out = tmp_path / "demo"
    args = ["demo", "--steps", "2500", "--eval-episodes", "4", "--episodes", "1", "--out", str(out)]
    assert main(args) == 0
    assert (out / "agent" / "model.safetensors").is_file() and (out / "agent" / "buffer.npz").is_file()
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["episodes"] == 4
    from support.readback import Recording

    for name in ("episodes.rrd", "episodes-jsbsim.rrd"):
        entities = Recording(out / name).entities()
        assert "/series/u_e/ep0000" in entities and "/series/u_a/ep0000" in entities
        assert "/fields/u_e" in entities and "/fields/u_a" in entities


def test_evaluate_records_its_first_episodes_by_default(tmp_path):
    run = tmp_path / "run"
    train = [
        "train",
        "--steps",
        "1500",
        "--ensemble",
        "2",
        "--hidden",
        "16",
        "--learning-starts",
        "500",
        "--no-progress",
        "--out",
        str(run),
    ]
    assert main(train) == 0
    assert main(["evaluate", str(run), "--episodes", "3", "--record-episodes", "2", "--seed", "7"]) == 0
    recording = run / "evaluate" / "kinematic-seed7" / "episodes.rrd"
    from support.readback import Recording

    entities = Recording(recording).entities()
    assert "/series/u_e/ep0001" in entities and "/series/u_e/ep0002" not in entities
    res = _cli("evaluate", str(run), "--record-episodes", "0")
    assert res.returncode == 2 and "--record-episodes: must be >= 1, or --no-record (got 0)" in res.stderr
