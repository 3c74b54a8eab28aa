"""The safety study: its design's bad input is one line, arms fly paired starts, the random control flies
its monitored arm's measured switching, and a tiny study runs end to end, writes its report and resumes
without re-flying."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flightuq.errors import ConfigError
from flightuq.study.safety.design import SafetyDesign, load_design

ROOT = Path(__file__).resolve().parents[1]

TINY = """
[sweep]
name = "tiny-safety"

[train]
scenario = "paper"
total_steps = 300
num_envs = 4
learning_starts = 100
hidden_sizes = [16, 16]
ensemble_size = 2
batch_size = 32
lambda_e = 1e-3
checkpoint_interval = 300
keep_checkpoints = 1

[grid]
seed = [0]

[study]
episodes = 3
calibration_episodes = 3
jsbsim_episodes = 0
channels = ["both"]
alphas = [0.1]
horizons = [5]
recorded_pairs = 1

[[study.monitor]]
contingency = "baseline"
thresholds = [1.0]

[[study.shift]]
name = "paper"
scenario = "paper"
set = { timing = { max_decisions = 80 } }  # short episodes: the tiny agent does not reach the goal
moved = "nothing"
observed = "-"

[[study.shift]]
name = "long-range"
scenario = "paper"
set = { detectors = [{ lat_deg = 0.0, lon_deg = 1.5, range_m = 25000.0 }], timing = { max_decisions = 80 } }
moved = "the detector's range"
observed = "no"
"""


def _design(extra: str = "", **study: object) -> SafetyDesign:
    import tomllib

    data = tomllib.loads(TINY + extra)
    data["study"].update(study)
    return SafetyDesign.from_table(data["study"], "s.toml")


def test_the_shipped_designs_load_with_every_shift_and_the_arms_of_docs_safety_md():
    full = load_design(ROOT / "studies" / "safety.toml")
    assert len(full.arms) == 35 and full.episodes == 200
    assert {a.name for a in full.arms if a.kind == "random"} == {
        a.name.replace("monitor-", "random-") for a in full.arms if a.kind == "monitor"
    }
    quick = load_design(ROOT / "studies" / "safety-quick.toml")
    assert quick.names == full.names and len(quick.shifts) == 11


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"monitor": [{"contingency": "baseline", "thresholds": []}]},
            r"study\.monitor\[0\]\.thresholds: must be a non-empty list",
        ),
        ({"alphas": [0.0]}, r"study\.alphas: must be a number in \(0, 1\) \(got 0\.0\)"),
        ({"alphas": [1.5]}, r"study\.alphas: must be a number in \(0, 1\)"),
        ({"channels": ["fear"]}, r"study\.channels: must be a non-empty list of epistemic, aleatoric, both"),
        ({"episodes": 0}, r"study\.episodes: must be an integer >= 1"),
        (
            {"monitor": [{"contingency": "pray", "thresholds": [1.0]}]},
            r"study\.monitor\[0\]\.contingency: must be one of descend-uncertainty, .* \(got 'pray'\)",
        ),
        ({"normalise": "gamma"}, r"study\.normalise: must be z"),
        ({"colour": 1}, r"study\.colour: unknown key"),
        (
            {"shift": [{"name": "x", "scenario": "no-such-scenario"}]},
            r"study\.shift\[0\]\.scenario: .*no-such-scenario",
        ),
        (
            {
                "shift": [
                    {
                        "name": "x",
                        "scenario": "paper",
                        "set": {"detectors": [{"lat_deg": 0.0, "lon_deg": 1.5, "range_m": -1.0}]},
                    }
                ]
            },
            r"study\.shift\[0\]\.set: .*detectors\[0\]\.range_m",
        ),
        (
            {"shift": [{"name": "x", "scenario": "paper", "arms": ["policy", "nope"]}]},
            r"study\.shift\[0\]\.arms: unknown arm 'nope'",
        ),
    ],
)
def test_bad_design_input_is_one_line_naming_the_key(change, message):
    with pytest.raises(ConfigError, match=r"^s\.toml: " + message) as e:
        _design(**change)
    assert "\n" not in str(e.value)


def test_an_unknown_shift_on_the_command_line_is_one_line_exit_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightuq.cli",
            "safety",
            "--scale",
            "quick",
            "--shifts",
            "paper,moon",
            "--out",
            str(tmp_path / "s"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        "flightuq safety: error: --shifts moon: unknown shift; allowed: paper, ring, paper-north, "
        "detector-on-route, long-range, paper-wind, paper-wind-random, paper-storm, paper-737, jsbsim-paper, "
        "jsbsim-paper-north"
    ]
    assert not (tmp_path / "s").exists()


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    from flightuq.workflows.common import RecordingOptions
    from flightuq.workflows.options import SafetyOptions
    from flightuq.workflows.safety import safety

    folder = tmp_path_factory.mktemp("safety")
    config = folder / "tiny.toml"
    config.write_text(TINY)
    lines: list[str] = []
    options = SafetyOptions(
        scale=str(config),
        out=folder / "study",
        workers=1,
        progress=False,
        recording=RecordingOptions(record=False),
    )
    result = safety(options, say=lines.append)
    return options, result, lines


def test_paired_starts_are_the_same_in_every_arm(tiny_study):
    from flightuq.study.safety.cells import read_cells

    _, result, _ = tiny_study
    cells = [c for c in read_cells(result.folder) if c.shift == "long-range"]
    assert {c.arm for c in cells} == {
        "policy",
        "baseline",
        "monitor-both-baseline-t1",
        "random-both-baseline-t1",
        "conformal-both-a0.1",
    }
    starts = {c.arm: [r["seed"] for r in c.rows] for c in cells}
    assert all(s == [100_000, 100_001, 100_002] for s in starts.values())
    by_arm = {c.arm: c for c in cells}
    # The random control flew with the rates its monitored arm measured on the same starts.
    assert by_arm["random-both-baseline-t1"].switching == by_arm["monitor-both-baseline-t1"].switching
    assert set(by_arm["monitor-both-baseline-t1"].switching) >= {"rate", "mean_hold", "engagements"}

    # The same seed is the same start whoever flies: the first recorded position of every arm agrees.
    import gymnasium as gym

    from flightuq.controllers.baseline import BaselineController
    from flightuq.episodes.loop import fly_episode
    from flightuq.registration import KINEMATIC_ID
    from flightuq.study.safety.flying import load_setup
    from flightuq.study.safety.shifts import shift_scenario

    design = load_design(result.folder / "sweep.toml")
    scenario = shift_scenario(design.shift("long-range"))
    setup = load_setup("main/seed=0", result.folder / "runs" / "main" / "seed=0")
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    a = fly_episode(env, setup.policy, seed=100_001)
    b = fly_episode(env, BaselineController(scenario), seed=100_001)
    assert (a.lat_deg[0], a.lon_deg[0], a.heading_deg[0]) == (b.lat_deg[0], b.lon_deg[0], b.heading_deg[0])
    policy = next(c for c in cells if c.arm == "policy")
    assert policy.rows[1]["decisions"] == len(a.step) - 1 and policy.rows[1]["outcome"] == a.outcome


def test_the_tiny_study_writes_report_and_safety_json_with_every_cell(tiny_study):
    _, result, _ = tiny_study
    assert result.failed == []
    data = json.loads((result.folder / "safety.json").read_text())
    assert set(data) == {"design", "verdict_rules", "measures", "episodes"}
    assert set(data["measures"]["shifts"]) == {"paper", "long-range"}
    arm = data["measures"]["shifts"]["paper"]["arms"]["monitor-both-baseline-t1"]
    assert set(arm) >= {"rates", "vs_policy", "vs_random", "verdict"}
    assert arm["verdict"] in ("safer", "less safe", "no detectable effect", "no better than random switching")
    assert len(data["episodes"]) == 2 * 5 * 3 + 3  # shifts x arms x starts (one agent), and calibration
    assert sum(r["shift"] == "calibration" for r in data["episodes"]) == 3
    assert {"auroc", "risk_coverage", "takeaway"} <= set(data["measures"]["shifts"]["long-range"])
    calibration = data["measures"]["calibration"]["conformal-both-a0.1"]
    assert set(calibration["shifts"]) == {"paper", "long-range"} and "achieved" in calibration
    report = (result.folder / "report.md").read_text()
    assert "## What to take from it" in report and "## long-range" in report and "## Verdict rules" in report
    for png in ("failure-differences.png", "risk-coverage-paper.png", "auroc.png"):
        assert (result.folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_study_resumes_without_reflying_and_report_only_rebuilds(tiny_study, tmp_path):
    from dataclasses import replace

    from flightuq.study.safety.cells import cell_path
    from flightuq.workflows.safety import safety

    options, result, _ = tiny_study
    cell = cell_path(result.folder, "main/seed=0", "paper", "baseline")
    before = cell.stat().st_mtime_ns
    removed = cell_path(result.folder, "main/seed=0", "long-range", "random-both-baseline-t1")
    removed.unlink()
    lines: list[str] = []
    safety(options, say=lines.append)
    assert cell.stat().st_mtime_ns == before  # finished cells are skipped
    assert removed.is_file()  # the missing one was flown again, from its monitored arm's stored switching
    assert any("long-range: 1 arm(s) flown" in line for line in lines)
    assert not any("paper: " in line and "flown" in line for line in lines)
    rebuilt = safety(replace(options, report_only=result.folder, out=tmp_path / "again"), say=lambda _l: None)
    assert rebuilt.report.read_text().startswith("# Safety study")


def _ci(low: float, high: float):
    from flightuq.study.statistics import Interval

    return Interval((low + high) / 2, low, high, 5, 1000)


@pytest.mark.parametrize(
    ("vs_policy", "vs_random", "expected"),
    [
        ((-0.2, -0.1), (-0.1, -0.05), "safer"),
        ((-0.2, -0.1), (-0.1, 0.02), "no better than random switching"),
        ((-0.2, -0.1), None, "safer"),
        ((-0.05, 0.05), (-0.1, -0.05), "no detectable effect"),
        ((0.01, 0.1), (-0.1, -0.05), "less safe"),
    ],
)
def test_arm_verdicts_follow_the_ci_rules(vs_policy, vs_random, expected):
    from flightuq.study.safety.verdicts import arm_verdict

    assert arm_verdict(_ci(*vs_policy), _ci(*vs_random) if vs_random else None) == expected


def test_the_takeaway_says_the_monitor_does_not_help_and_why():
    from flightuq.study.safety.verdicts import shift_takeaway

    unobservable = shift_takeaway({"m": "no detectable effect"}, {"both": "no detectable signal"}, False, 0.3)
    assert unobservable.startswith("**the monitor does not help here**")
    assert "the hazard is not in the observation" in unobservable
    random_only = shift_takeaway(
        {"m": "no better than random switching"}, {"both": "predicts failure"}, True, 0.3
    )
    assert "no more than random switching" in random_only
    nothing = shift_takeaway({"m": "no detectable effect"}, {}, True, 0.0)
    assert "never failed" in nothing
    helps = shift_takeaway({"m": "safer", "n": "no detectable effect"}, {}, True, 0.3)
    assert helps.startswith("the monitor helps here: 1 of 2")


def test_a_design_edited_after_its_cells_were_flown_is_refused_before_anything_changes(tiny_study, tmp_path):
    from dataclasses import replace

    from flightuq.workflows.safety import safety

    options, result, _ = tiny_study
    edited = tmp_path / "edited.toml"
    edited.write_text(TINY.replace("episodes = 3\n", "episodes = 4\n", 1))
    before = sorted(p.stat().st_mtime_ns for p in result.folder.rglob("*.json"))
    with pytest.raises(
        ConfigError, match=r"edited\.toml: changed since the cells in .* were flown \(episodes\)"
    ):
        safety(replace(options, scale=str(edited)), say=lambda _l: None)
    assert sorted(p.stat().st_mtime_ns for p in result.folder.rglob("*.json")) == before


def test_too_few_starts_or_failures_give_no_verdict_whatever_the_interval():
    from flightuq.study.safety.verdicts import (
        MIN_FAILED_EPISODES,
        MIN_PAIRED_STARTS,
        arm_verdict,
        auroc_verdict,
    )
    from flightuq.study.statistics import Interval

    few = Interval(-0.5, -0.6, -0.4, 2, MIN_PAIRED_STARTS - 1)
    assert arm_verdict(few, None) == "no detectable effect"
    assert arm_verdict(Interval(-0.5, -0.6, -0.4, 2, MIN_PAIRED_STARTS), None) == "safer"
    strong = Interval(0.9, 0.85, 0.95, 2, 1000)
    assert auroc_verdict(strong, MIN_FAILED_EPISODES - 1) == "no detectable signal"
    assert auroc_verdict(strong, MIN_FAILED_EPISODES) == "predicts failure"


def test_the_study_on_ray_flies_the_same_cells_as_the_local_pool(tiny_study, tmp_path):
    """`--runs-on ray` (a fresh local instance of 2 CPUs): the agents train as Ray tasks and come back, the
    flights run as Ray tasks on bundles of them, and every cell's rows equal the local pool's."""
    pytest.importorskip("ray")
    from dataclasses import replace

    from flightuq.study.safety.cells import read_cells
    from flightuq.workflows.safety import safety

    options, result, _ = tiny_study
    lines: list[str] = []
    on_ray = safety(replace(options, out=tmp_path / "ray", runs_on="ray", workers=2), say=lines.append)
    assert on_ray.failed == []
    local = {(c.agent, c.shift, c.arm): c.rows for c in read_cells(result.folder)}
    remote = {(c.agent, c.shift, c.arm): c.rows for c in read_cells(on_ray.folder)}
    assert remote.keys() == local.keys() and len(local) == 2 * 5 + 1  # shifts x arms, and the calibration
    for key, rows in local.items():
        assert remote[key] == rows, key
    assert (on_ray.folder / "report.md").exists()
