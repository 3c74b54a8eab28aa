"""Messages that point the right way: a path named for what it is, limits that say the allowed range, inputs
read as a user wrote them (a BOM, a negative --bounds), advice that works (verify -> repair), a report line
that explains itself, and one convention for seeds and output options on every command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import tomli_w
from support.cli import flag, one_line, parsers

from flightuq.cli import build_parser, main
from flightuq.scenario import load_scenario


def scenario_file(tmp_path: Path, name: str = "mine", **changes) -> Path:
    data = load_scenario("paper-storm").to_dict()
    data["name"] = name
    for key, value in changes.items():
        data[key] = value
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def test_a_folder_given_as_a_scenario_is_named_a_folder(tmp_path, capsys):
    for args in (["scenario", "check", str(tmp_path)], ["fly", "--scenario", str(tmp_path), "--no-record"]):
        assert main(args) == 2
        line = one_line(capsys)
        assert f"{tmp_path}: is a folder; allowed: a scenario file (.toml) or a bundled name (" in line, line
        assert "no such" not in line


def test_a_file_given_as_a_run_is_named_a_file(tmp_path, capsys):
    notes = tmp_path / "notes.txt"
    notes.write_text("not a run\n")
    for args in (["evaluate", str(notes)], ["field", str(notes)], ["deploy", str(notes)]):
        assert main(args) == 2
        assert f"{notes}: is a file; allowed: a run folder" in one_line(capsys)
    assert main(["fly", "--controller", str(notes), "--no-record"]) == 2
    assert f"--controller {notes}: is a file but not a checkpoint; allowed:" in one_line(capsys)
    from flightuq.workflows.evaluate import EvaluateOptions, evaluate

    with pytest.raises(Exception, match=rf"^RUN {notes}: is a file; allowed: a run folder$"):
        evaluate(EvaluateOptions(run=notes))


def test_a_zone_radius_past_the_limit_says_the_allowed_range(tmp_path, capsys):
    zones = load_scenario("paper-storm").to_dict()["turbulence_zones"]
    zones[0]["radius_m"] = 1e9
    path = scenario_file(tmp_path, turbulence_zones=zones)
    assert main(["scenario", "check", str(path)]) == 2
    assert "key 'turbulence_zones[0].radius_m': must be > 0 and <= 1e+06 (got 1000000000.0)" in one_line(
        capsys
    )
    zones[0]["radius_m"] = 1e6
    assert main(["scenario", "check", str(scenario_file(tmp_path, turbulence_zones=zones))]) == 0


def test_a_scenario_file_with_a_utf8_bom_reads_as_without(tmp_path, capsys):
    plain = scenario_file(tmp_path, "plain")
    with_bom = tmp_path / "bom.toml"
    with_bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert load_scenario(with_bom).to_dict() == load_scenario(plain).to_dict()
    assert main(["scenario", "check", str(with_bom)]) == 0


def test_negative_bounds_parse_without_an_equals_sign(tmp_path):
    from flightuq.workflows.options import parse_bounds

    args = build_parser("field").parse_args(["field", str(tmp_path), "--bounds", "-1,1,0,3"])
    assert parse_bounds(args.bounds) == (-1.0, 1.0, 0.0, 3.0)
    args = build_parser("field").parse_args(["field", str(tmp_path), "--bounds", "-1.5,-0.5,-2,3"])
    assert parse_bounds(args.bounds) == (-1.5, -0.5, -2.0, 3.0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fly")
    assert main(["fly", "--episodes", "1", "--out", str(out)]) == 0
    return out / "episodes.rrd"


def test_verify_advises_repair_only_where_repair_recovers_something(recording, tmp_path, capsys):
    data = recording.read_bytes()
    half, start = tmp_path / "half.rrd", tmp_path / "start.rrd"
    half.write_bytes(data[: len(data) // 2])
    start.write_bytes(data[:2000])  # the header and part of the first message: nothing whole
    capsys.readouterr()
    assert main(["recording", "verify", str(half)]) == 1
    assert capsys.readouterr().out.endswith(f"`flightuq recording repair {half}` completes it\n")
    assert main(["recording", "repair", str(half)]) == 0
    capsys.readouterr()
    assert main(["recording", "verify", str(start)]) == 1
    out = capsys.readouterr().out
    assert "cut short before any part of it was complete, so `repair` cannot recover it" in out
    assert main(["recording", "repair", str(start)]) == 2  # as verify said
    assert sorted(p.name for p in tmp_path.iterdir()) == ["half.repaired.rrd", "half.rrd", "start.rrd"]


def test_the_calibration_limit_is_explained_and_turbulence_said_to_put_it_out_of_reach():
    from flightuq.episodes.compare import _calibration_note

    cal = {"decision": 50, "limit_percent": 5.0, "within_limit": False, "turbulence": True}
    note = _calibration_note(cal)
    assert "calibration target" in note and "in still air" in note and "turbulence" in note
    assert "says nothing against the calibration" in note
    still = _calibration_note({**cal, "turbulence": False})
    assert "turbulence" not in still and "not a stand-in for JSBSim's on this scenario" in still


def test_every_command_that_flies_has_one_seed_convention():
    """--seed S: episode k is reset with S + k, default 0, on every command that flies episodes."""
    seeds = {
        words[0]: action
        for words, parser in parsers()
        for action in parser._actions
        if "--seed" in action.option_strings and words[0] != "train"
    }
    assert set(seeds) >= {"fly", "evaluate", "compare", "deploy", "demo"}
    for command, action in seeds.items():
        assert action.default == 0, command
        assert "episode k is reset with seed + k" in action.help, command


def test_every_output_option_is_called_out(tmp_path):
    """--out on every command that writes; evaluate's old --output is a hidden alias of it."""
    for words, parser in parsers():
        outputs = [flag(a) for a in parser._actions if getattr(a.type, "kind", "").endswith("-out")]
        assert all(o == "--out" for o in outputs if o != "--output"), (words, outputs)
    evaluate = build_parser("evaluate")
    target = tmp_path / "x.json"
    assert evaluate.parse_args(["evaluate", str(tmp_path), "--output", str(target)]).out == target
    assert "--output" not in evaluate._subparsers._group_actions[0].choices["evaluate"].format_help()


def test_evaluate_writes_its_json_to_out(tmp_path, capsys):
    from support.cli import train_tiny_run

    run = train_tiny_run(tmp_path / "run")
    for option in ("--out", "--output"):
        target = tmp_path / f"evaluate{option}.json"
        assert main(["evaluate", str(run), "--episodes", "2", "--no-record", option, str(target)]) == 0
        assert json.loads(target.read_text())["episodes"] == 2
