"""Rebuilding a report from folders made otherwise than by the study command: a plain sweep's own field
snapshot steps are the ones read; runs that are not an exploration study are refused in one line."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from support.cli import one_line
from test_study import FIELD_STEPS, LAMBDAS, write_run

from flightuq.cli import main
from flightuq.study.settings import PAPER_FIELD_STEPS
from flightuq.workflows.reproduce import _stored_settings


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """Runs whose snapshots are at FIELD_STEPS, in a folder with the sweep.toml of a plain `flightuq sweep`
    (a [train] table with field_steps, no [study] table)."""
    root = tmp_path_factory.mktemp("sweep")
    for lam in LAMBDAS[:3]:
        write_run(root, f"agent{lam:g}-seed0", lam, 0)
    steps = ", ".join(map(str, FIELD_STEPS))
    (root / "sweep.toml").write_text(f'[sweep]\nname = "mine"\n\n[train]\nfield_steps = [{steps}]\n')
    return root


def test_a_plain_sweeps_report_reads_its_own_snapshot_steps(sweep):
    assert FIELD_STEPS != PAPER_FIELD_STEPS
    settings, title = _stored_settings(sweep)
    assert settings.field_steps == FIELD_STEPS and title == "Study report: mine"


def test_a_study_table_still_decides_the_steps(sweep, tmp_path):
    study = tmp_path / "study"
    shutil.copytree(sweep, study)
    (study / "sweep.toml").write_text('[sweep]\nname = "s"\n\n[study]\nfield_steps = [20000, 60000]\n')
    assert _stored_settings(study)[0].field_steps == (20_000, 60_000)


def test_explore_report_only_refuses_runs_that_are_not_an_exploration_study(sweep, tmp_path, capsys):
    before = sorted(sweep.rglob("*"))
    assert main(["explore", "--report-only", str(sweep), "--out", str(tmp_path / "report")]) == 2
    line = one_line(capsys)
    assert (
        f"--report-only {sweep}: " in line and "is not an exploration study run (heading_weight = 1" in line
    )
    assert "flightuq reproduce --report-only" in line
    assert sorted(sweep.rglob("*")) == before and not (tmp_path / "report").exists()
