"""The transfer experiment's comparisons (tools/transfer_study.py): paired by episode on the same starts, a
CI over seeds x episodes that says higher / lower / inconclusive, the control's noise floor, and a report and
figure that state n."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "transfer_study.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("transfer_study", TOOL)
    module = importlib.util.module_from_spec(spec)
    sys.modules["transfer_study"] = module
    spec.loader.exec_module(module)
    return module


def _row(method: str, seed: int, scenario: str, wins: int, episodes: int = 10, wall: float = 100.0) -> dict:
    outcomes = ["success"] * wins + ["detected"] * (episodes - wins)
    return {
        "method": method,
        "seed": seed,
        "scenario": scenario,
        "run": f"{method}-{scenario}-s{seed}",
        "step": 1000,
        "wall_s": wall,
        "train_wall_s": wall,
        "success_rate": wins / episodes,
        "detection_rate": 1 - wins / episodes,
        "failure_rate": 0.0,
        "outcomes": outcomes,
    }


def _study(rows: list[dict], seeds: list[int], replicates: list[int]) -> dict:
    runs = {
        r["run"]: {
            "command": "flightuq train",
            "steps": 1000,
            "train_wall_s": 100.0,
            "decisions_per_s": 10.0,
            "process_wall_s": 100.0,
            "stopped_at": None,
            "parent": None,
        }
        for r in rows
    }
    for seed in [*seeds, *replicates]:
        runs.setdefault(f"a-paper-s{seed}", next(iter(runs.values())))
    settings = {"seeds": seeds, "episodes": 10, "curve_episodes": 10, "replicates": replicates}
    return {"settings": settings | {"eval_seeds": "30000 + k, k < 10"}, "runs": runs, "rows": rows}


def test_comparisons_pair_episodes_and_say_what_their_ci_shows(tool, tmp_path):
    rows = []
    for seed in (0, 1, 2):
        rows += [
            _row("a", seed, "paper-storm", 2),
            _row("b", seed, "paper-storm", 9),  # +70 points on every seed
            _row("f", seed, "paper-storm", [9, 2, 5][seed]),  # -> b - f: 0, +70, +40
        ]
    rows += [_row("a", 3, "paper-storm", 5), _row("a", 4, "paper-storm", 3)]  # the control's replicates
    study = _study(rows, [0, 1, 2], [3, 4])
    found = {(c["treated"], c["control"]): c for c in tool.comparisons(study)}
    ba = found[("b", "a")]
    assert ba["interval"]["estimate"] == pytest.approx(0.7) and ba["says"] == "higher"
    assert ba["interval"]["agents"] == 3 and ba["interval"]["n"] == 30  # seeds x episodes
    bf = found[("b", "f")]
    assert bf["interval"]["estimate"] == pytest.approx(np.mean([0.0, 0.7, 0.4]))
    # Episode-paired: b - f on seed 0 is 0 on every episode, so a resample of seeds {0, 0, 0} gives 0: the CI
    # reaches down to 0 and the comparison cannot say higher.
    assert bf["interval"]["low"] <= 0.0 and bf["says"] == "inconclusive"
    # The noise floor: (a) at seeds 0..4 succeeds 2, 2, 2, 5 and 3 of 10: up to 30 points apart.
    assert ba["noise"] == {"seeds": 5, "spread": pytest.approx(0.3)}
    text = tool.report(study)
    (line,) = [x for x in text.splitlines() if x.startswith("| paper-storm | (b) − (a): JSBSim fine-tuning")]
    assert "| +70 [" in line and "| 3 × 10 | higher | 30 points (5 seeds) |" in line
    # Each method's success over its own seeds: (a) over the study's and the replicates'.
    summaries = {(x["scenario"], x["method"]): x for x in tool.success_summaries(study)}
    a = summaries[("paper-storm", "a")]
    assert a["seeds"] == [0, 1, 2, 3, 4] and a["rates"] == pytest.approx([0.2, 0.2, 0.2, 0.5, 0.3])
    assert a["is_ci"] and a["interval"]["estimate"] == pytest.approx(0.28) and a["interval"]["n"] == 50
    assert a["interval"]["low"] < 0.28 < a["interval"]["high"]
    assert "| paper-storm | (a) kinematic, flown on JSBSim | 5 × 10 | 28 % [" in text
    # Every outcome has its column: (b)'s seed 0 succeeded 9, was detected once, never timed out or failed.
    assert "| paper-storm | (b) (a) fine-tuned on JSBSim | 0 | 90% | 10% | 0% | 0% |" in text
    tool.figure(study, tmp_path / "transfer.png")
    assert (tmp_path / "transfer.png").stat().st_size > 5_000


def test_two_seeds_are_inconclusive_whatever_the_difference(tool):
    rows = [_row(m, seed, "paper", w) for seed in (0, 1) for m, w in (("a", 0), ("b", 10))]
    (found,) = [c for c in tool.comparisons(_study(rows, [0, 1], [])) if c["treated"] == "b"]
    assert found["interval"]["estimate"] == pytest.approx(1.0) and found["says"] == "inconclusive"
    (b,) = [x for x in tool.success_summaries(_study(rows, [0, 1], [])) if x["method"] == "b"]
    assert not b["is_ci"]  # two seeds: no interval, and the report prints none
    assert "| paper | (b) (a) fine-tuned on JSBSim | 2 × 10 | 100 % | 0: 100, 1: 100 |" in tool.report(
        _study(rows, [0, 1], [])
    )


@pytest.mark.slow
def test_c_stops_at_bs_wall_time_even_started_in_the_background_and_is_read_to_its_stop_point(tool, tmp_path):
    import json
    import signal

    s = tool.Settings(out=tmp_path, seeds=[0])
    args = ["--scenario", "paper", "--steps", "6000", "--checkpoint-every", "400", "--seed", "0"]
    # As a shell starts a background job (`nohup ... &`): SIGINT ignored, and so in the trainer it starts.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        run = tool.train(s, "c-paper-s0", args, stop_after_s=1.0)
    finally:
        signal.signal(signal.SIGINT, previous)
    done = json.loads((run / "done.json").read_text())
    found = tool.checkpoints(run)
    assert done["stopped_at"] is not None and found[-1][0] < 6000  # stopped before its steps
    assert tool.model_meta(found[-1][1])["elapsed_s"] >= 1.0
    # Its points end at the checkpoint that called the stop; the one it wrote as it stopped is a step later.
    trigger = next(i for i, (step, _) in enumerate(found) if step == done["stopped_at"])
    until = tool.model_meta(found[trigger][1])["elapsed_s"]
    assert tool.curve_points(run, 10**9, until)[-1] == found[trigger][1] and trigger == len(found) - 2
    assert tool.run_summary(run, until)["trained_on_to"] is None  # stopped there
    # A (c) that ignored the stop and trained on to its end (a final model): read to its stop point all the
    # same, and the summary says how far it went on.
    (step, ckpt) = found[1]
    until = tool.model_meta(ckpt)["elapsed_s"]
    (run / "model.safetensors").write_bytes(found[-1][1].read_bytes())
    assert (
        tool.curve_points(run, 10**9, until)[-1] == ckpt and tool.curve_points(run, 10**9)[-1] == found[-1][1]
    )
    summary = tool.run_summary(run, until)
    assert summary["steps"] == step and summary["trained_on_to"] == found[-1][0]
    assert tool.run_summary(run)["trained_on_to"] is None


def test_report_only_writes_the_study_folder_as_dir_in_the_runs_commands_and_parents(tool, tmp_path):
    import json
    import subprocess

    rows = [_row(m, seed, "paper", w) for seed in (0, 1, 2) for m, w in (("a", 5), ("b", 8))]
    study = _study(rows, [0, 1, 2], [])
    out = tmp_path / "study"
    out.mkdir()
    parent = out / "runs" / "a-paper-s0"
    study["runs"]["b-paper-s0"] = study["runs"]["b-paper-s0"] | {
        "command": f"flightuq train --init-from {parent} --steps 10 --out {out / 'runs' / 'b-paper-s0'}",
        "parent": str(parent),
    }
    (out / "transfer.json").write_text(json.dumps(study))
    via_link = tmp_path / "link"
    via_link.symlink_to(out)  # the folder named another way: its commands still match it
    done = subprocess.run(
        [sys.executable, str(TOOL), "--out", str(via_link), "--report-only"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    expect = "flightuq train --init-from DIR/runs/a-paper-s0 --steps 10 --out DIR/runs/b-paper-s0"
    run = json.loads((out / "transfer.json").read_text())["runs"]["b-paper-s0"]
    assert run["command"] == expect and run["parent"] == "DIR/runs/a-paper-s0"
    report = (out / "report.md").read_text()
    assert f"`{expect}`" in report and str(tmp_path) not in report
    assert (out / "transfer.png").stat().st_size > 5_000


def test_the_report_counts_episodes_that_timed_out(tool):
    row = _row("b", 0, "paper-storm", 1, episodes=4)
    row |= {"outcomes": ["success", "truncated", "truncated", "failure"], "detection_rate": 0.0}
    row |= {"failure_rate": 0.25}
    text = tool.report(_study([row], [0], []))
    assert "| paper-storm | (b) (a) fine-tuned on JSBSim | 0 | 25% | 0% | 50% | 25% |" in text
