"""Field snapshots during training (`field_steps`): written at the first step at or after each listed step,
in `save_field`'s format, without changing the run; a resume keeps the ones it has and writes the later
ones; `--field-steps` and its companions refuse bad values in one line."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from test_agent_training import tiny as training_run

from flightuq.agent.config import TrainConfig
from flightuq.agent.options import configure
from flightuq.agent.train import Trainer
from flightuq.cli import build_parser, main
from flightuq.episodes.fields import load_field
from flightuq.run_files import field_file

torch.set_num_threads(1)
TIMING = ("env_steps_per_s", "grad_steps_per_s", "wall_s", "learner_wait_share")
FIELDS = dict(field_steps=(301, 302, 700), field_grid="5x9", field_headings=4)


def tiny(total: int = 1000, **train) -> TrainConfig:
    """test_agent_training's tiny run with narrower networks, and these TrainConfig settings."""
    return dataclasses.replace(training_run(total, hidden_sizes=(32, 32), batch_size=32), **train)


def untimed(out: Path) -> list[dict]:
    lines = (out / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING} for line in lines]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("fields")
    Trainer(tiny(**FIELDS), root / "with").run()
    Trainer(tiny(), root / "without").run()
    return root / "with", root / "without"


def test_snapshots_land_at_the_first_step_at_or_after_each_listed_step(runs):
    out, _ = runs
    names = sorted(p.name for p in (out / "fields").iterdir())
    assert names == ["step-301.npz", "step-302.npz", "step-700.npz"]
    taken = {}
    for target in FIELDS["field_steps"]:
        with np.load(field_file(out, target)) as data:
            assert set(data.files) == {
                "lat_deg", "lon_deg", "headings_deg", "u_e", "u_a", "step", "target_step", "metadata"
            }  # fmt: skip
        field, meta, extra = load_field(field_file(out, target))
        step = int(extra["step"])
        assert int(extra["target_step"]) == target == meta["target_step"] and meta["step"] == step
        assert target <= step < target + 4  # 4 aircraft: the step moves by at most 4 per decision
        assert field.u_e.shape == field.u_a.shape == (5, 9) and len(field.headings_deg) == 4
        assert (len(field.lat_deg), len(field.lon_deg)) == (5, 9)
        assert np.all(np.isfinite(field.u_e)) and np.all(field.u_e >= 0) and np.all(field.u_a > 0)
        taken[target] = (step, field.u_e)
    # 301 and 302 fall in one decision: one field, taken once; the critics learned before 700.
    assert taken[301][0] == taken[302][0] and np.array_equal(taken[301][1], taken[302][1])
    assert not np.array_equal(taken[301][1], taken[700][1])


def test_snapshots_do_not_change_the_training_run(runs):
    with_fields, without = runs
    assert untimed(with_fields) == untimed(without)
    assert not (without / "fields").exists()


def test_a_resume_keeps_the_snapshots_it_has_and_writes_the_later_ones(runs, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(runs[0], out)
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "fields").iterdir()}
    said: list[str] = []
    steps = (301, 302, 700, 900, 1200)
    Trainer(tiny(1400, **{**FIELDS, "field_steps": steps}), out, resume=True, say=said.append).run()
    after = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "fields").iterdir()}
    assert {k: after[k] for k in before} == before  # not rewritten
    # 900 was added after the run had passed it: not taken at a later step, and said so.
    assert set(after) - set(before) == {"step-1200.npz"}
    assert any("step 900 of --field-steps was passed before this resume (step 1000)" in s for s in said)
    _, meta, extra = load_field(field_file(out, 1200))
    assert 1200 <= int(extra["step"]) < 1204 and meta["target_step"] == 1200


def parse(*argv: str) -> TrainConfig:
    return configure(build_parser().parse_args(["train", *argv]))[0]


def test_field_steps_take_commas_or_words():
    assert parse("--field-steps", "100000,200000").field_steps == (100_000, 200_000)
    assert parse("--field-steps", "100000", "150000,200000").field_steps == (100_000, 150_000, 200_000)
    assert parse("--field-grid", "31x61", "--field-headings", "8").field_shape() == (31, 61)
    assert TrainConfig().field_steps == () and TrainConfig().field_shape() == (61, 121)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--field-steps", "100,abc"], "--field-steps: must be int values separated by commas or spaces"),
        (["--field-steps", "200,100"], "--field-steps: must be strictly increasing positive integers"),
        (["--field-steps", "0"], "--field-steps: must be strictly increasing positive integers"),
        (["--steps", "1000", "--field-steps", "500,2000"], "of at most --steps (1000)"),
        (["--env", "CartPole-v1", "--field-steps", "100"], "--field-steps: needs a flightuq env"),
        (["--field-grid", "61"], "--field-grid: must be NLATxNLON, each 2..2000 (got '61')"),
        (["--field-grid", "1x5"], "--field-grid: must be NLATxNLON"),
        (["--field-headings", "0"], "--field-headings: must be >= 1 (got 0)"),
    ],
)
def test_bad_field_options_give_one_line_and_exit_2(tmp_path, capsys, args, message):
    assert main(["train", *args, "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()
