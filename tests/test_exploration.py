"""The exploration study (flightuq/study/exploration.py, flightuq explore): the measures on hand-made evaluations
(censoring), the verdict rules on constructed inputs, the position reconstruction behind the coverage against
positions flown, the report from hand-made run folders, and the command's bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import buffer_file, checkpoint_file
from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.cli import main
from flightuq.geodesy import inverse
from flightuq.scenario import load_scenario
from flightuq.study import exploration as ex


def _evals(*pairs: tuple[int, float]) -> list[dict]:
    return [{"step": s, "success_rate": v} for s, v in pairs]


# ---- measures


def test_steps_to_the_target_and_first_success_read_the_first_evaluation_there():
    evals = _evals((3000, 0.95), (1000, 0.0), (2000, 0.3), (4000, 0.85), (5000, 0.9), (6000, 1.0))
    assert ex.steps_to_first_success(evals) == 2000  # out of order on purpose: read by step
    assert ex.steps_to_target(evals) == 5000  # 3000 alone fell back at 4000: two in a row count
    assert ex.steps_to_target(evals, consecutive=1) == 3000
    assert ex.final_success(evals) == 1.0  # the last by step, not by position in the file


def test_a_target_never_reached_is_none_not_the_budget():
    evals = _evals((1000, 0.0), (2000, 0.5), (3000, 0.89))
    assert ex.steps_to_target(evals) is None
    assert ex.steps_to_first_success(_evals((1000, 0.0), (2000, 0.0))) is None
    assert ex.final_success([]) is None
    assert ex.steps_to_target(_evals((1000, 0.9), (2000, 0.9))) == 1000  # exactly 90 % counts
    assert ex.steps_to_target(_evals((1000, 0.9))) is None  # once is not twice


def test_sustained_90_percent_is_the_first_step_that_holds_to_the_end():
    assert ex.steps_to_sustained(_evals((1000, 0.9), (2000, 0.5), (3000, 0.95), (4000, 1.0))) == 3000
    assert ex.steps_to_sustained(_evals((1000, 0.95), (2000, 0.5))) is None  # touched 90 % and collapsed
    assert ex.steps_to_sustained([]) is None


def test_median_steps_counts_not_reached_as_infinite():
    assert ex.median_steps([1000, None, None]) == float("inf")
    assert ex.median_steps([1000, 2000, None]) == 2000
    assert ex.median_steps([1000, 3000]) == 2000


# ---- verdicts


@pytest.mark.parametrize(
    ("with_bonus", "without", "says"),
    [
        (3000, 4000, ex.FASTER),  # 0.75 x exactly
        (3100, 4000, ex.SAME),
        (4000, 3000, ex.SLOWER),
        (5000, None, ex.FASTER),  # reached where lambda_e = 0 did not
        (None, 5000, ex.SLOWER),
        (None, None, ex.SAME),
    ],
)
def test_compare_seed(with_bonus, without, says):
    assert ex.compare_seed(with_bonus, without) == says


def test_a_cell_helps_on_a_majority_of_seeds_and_not_on_half():
    helped = ex.cell_verdict(1.0, 10.0, "pair_min", {0: (2000, 4000), 1: (3000, None), 2: (5000, 5000)})
    assert helped.status == ex.HELPED and (helped.faster, helped.slower) == (2, 0)
    half = ex.cell_verdict(1.0, 10.0, "pair_min", {0: (2000, 4000), 1: (5000, 5000)})
    assert half.status == ex.NO_EFFECT  # 1 of 2 is not more than half
    hurt = ex.cell_verdict(1.0, 10.0, "mean", {0: (None, 4000), 1: (8000, 4000), 2: (2000, 4000)})
    assert hurt.status == ex.HURT and (hurt.faster, hurt.slower) == (1, 2)
    split = ex.cell_verdict(1.0, 1.0, "mean", {0: (None, 4000), 1: (2000, 4000), 2: (None, None)})
    assert split.status == ex.NO_EFFECT
    assert ex.cell_verdict(1.0, 1.0, "mean", {}).status == ex.NO_EFFECT


def _cell(status: str, distance: float = 1.0) -> ex.CellVerdict:
    return ex.CellVerdict(distance, 10.0, "pair_min", status)


def test_distance_and_overall_verdicts():
    assert ex.distance_verdict([_cell(ex.HELPED), _cell(ex.NO_EFFECT)]) == ex.HELPED
    assert ex.distance_verdict([_cell(ex.HELPED), _cell(ex.HURT)]) == ex.MIXED
    assert ex.distance_verdict([_cell(ex.HURT), _cell(ex.NO_EFFECT)]) == ex.HURT
    assert ex.distance_verdict([_cell(ex.NO_EFFECT)]) == ex.NO_EFFECT
    h, n, x, m = ex.HELPED, ex.NO_EFFECT, ex.HURT, ex.MIXED
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: n}) == ex.CLAIM_HELD
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: x}) == ex.CLAIM_INCONCLUSIVE  # hurt somewhere
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: m}) == ex.CLAIM_INCONCLUSIVE
    assert ex.overall_verdict({0.5: h, 1.0: n, 3.0: n}) == ex.CLAIM_INCONCLUSIVE  # not a majority
    assert ex.overall_verdict({0.5: n, 1.0: x, 3.0: m}) == ex.CLAIM_NOT_HELD
    assert ex.overall_verdict({}) == ex.CLAIM_NOT_HELD


# ---- coverage


def _flown(scenario_name: str, n: int = 8, steps: int = 120) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(observations, lat, lon) of random flights on the kinematic vector env, across autoresets."""
    from flightuq.registration import KINEMATIC_ID, make_vector_env

    env = make_vector_env(KINEMATIC_ID, n, load_scenario(scenario_name))
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=5)
    rows, lats, lons = [], [], []
    try:
        for _ in range(steps):
            rows.append(obs.copy())
            lats.append(np.array(info["lat_deg"]))
            lons.append(np.array(info["lon_deg"]))
            obs, _, _, _, info = env.step(rng.uniform(-1, 1, (n, 1)).astype(np.float32))
    finally:
        env.close()
    return np.concatenate(rows), np.concatenate(lats), np.concatenate(lons)


def test_positions_rebuilt_from_observations_are_the_positions_flown():
    s = load_scenario("sparse-3")
    obs, lat, lon = _flown("sparse-3")
    d = s.detectors[0]
    got_lat, got_lon = ex.positions_from_observations(
        obs, d.lat_deg, d.lon_deg, s.observation.distance_scale_m
    )
    miss, _ = inverse(got_lat, got_lon, lat, lon)
    assert miss.max() < 1.0  # metres: the float32 observation's resolution, far below a 5.6 km cell


def test_coverage_counts_states_per_cell_inside_the_box_only():
    lat_edges, lon_edges = ex.coverage_edges(2.0)
    assert (len(lat_edges) - 1, len(lon_edges) - 1) == (60, 30)  # lat -1.5..1.5, lon 1.75..3.25 in 0.05
    lat = np.array([0.01, 0.02, 0.01, 1.0, 2.0, 0.0])
    lon = np.array([3.01, 3.02, 2.01, 2.5, 2.5, 1.0])  # two in one cell; the last two outside the box
    counts = ex.coverage_counts(lat, lon, 2.0)
    assert counts.sum() == 4 and counts.max() == 2
    assert ex.coverage_fraction(counts) == pytest.approx(3 / (60 * 30))


def test_read_observations_takes_the_final_buffer_else_the_newest_checkpoint(tmp_path):
    buf = ReplayBuffer(100, 3, 1)
    obs = np.arange(30, dtype=np.float32).reshape(10, 3)
    buf.add(obs, np.zeros((10, 1)), np.zeros(10), obs, np.zeros(10, dtype=bool))
    (tmp_path / "checkpoints").mkdir()
    other = ReplayBuffer(100, 3, 1)
    other.add(obs[:2], np.zeros((2, 1)), np.zeros(2), obs[:2], np.zeros(2, dtype=bool))
    other.save(buffer_file(tmp_path, 80))
    buf.save(buffer_file(tmp_path, 1000))  # the newest by step, not by name
    other.save(buffer_file(tmp_path, 2000))  # no checkpoint beside it: not a checkpoint's buffer
    for step in (80, 1000):
        checkpoint_file(tmp_path, step).write_bytes(b"")
    np.testing.assert_array_equal(ex.read_observations(tmp_path), obs)
    small = ReplayBuffer(4, 3, 1)  # wrapped: oldest first
    small.add(obs, np.zeros((10, 1)), np.zeros(10), obs, np.zeros(10, dtype=bool))
    small.save(tmp_path / "buffer.npz")
    np.testing.assert_array_equal(ex.read_observations(tmp_path), obs[-4:])
    assert ex.read_observations(tmp_path / "nothing") is None


# ---- the report, from hand-made run folders


def _run_folder(root: Path, scenario: str, lam: float, seed: int, evals: list[dict], flown: tuple) -> None:
    folder = root / "runs" / "main" / f"scenario={scenario},lambda_e={lam:g},seed={seed}"
    folder.mkdir(parents=True)
    config = TrainConfig(
        scenario=scenario, total_steps=3000, eval_interval=1000, agent=AgentConfig(lambda_e=lam, seed=seed)
    )
    (folder / "config.json").write_text(json.dumps(config.to_dict()))
    (folder / "scenario.json").write_text(json.dumps(load_scenario(scenario).to_dict()))
    (folder / "metrics.jsonl").write_text(
        "".join(json.dumps({"step": s, "runaway": False}) + "\n" for s in (1000, 2000, 3000))
    )
    (folder / "evals.jsonl").write_text("".join(json.dumps(e) + "\n" for e in evals))
    obs = flown[0]
    buf = ReplayBuffer(10_000, obs.shape[1], 1)
    buf.add(obs, np.zeros((len(obs), 1)), np.zeros(len(obs)), obs, np.zeros(len(obs), dtype=bool))
    buf.save(folder / "buffer.npz")


def test_report_from_run_folders_gives_verdicts_figures_and_numbers(tmp_path, monkeypatch):
    from flightuq.workflows import explore

    monkeypatch.setattr(explore, "RANDOM_EPISODES", 8)
    flown = _flown("sparse-1", n=4, steps=40)
    for seed in (0, 1):
        _run_folder(tmp_path, "sparse-1", 0.0, seed, _evals((1000, 0.0), (2000, 0.5), (3000, 0.5)), flown)
        _run_folder(tmp_path, "sparse-1", 10.0, seed, _evals((1000, 0.2), (2000, 0.9), (3000, 1.0)), flown)
    report = explore.build_report(tmp_path, tmp_path, say=lambda _line: None)
    text = report.read_text()
    verdicts = json.loads((tmp_path / "verdicts.json").read_text())
    assert verdicts["by_distance"] == {"1": ex.HELPED} and verdicts["overall"] == ex.CLAIM_HELD
    assert verdicts["cells"][0]["per_seed"]["0"] == {"with": 2000, "without": None, "says": ex.FASTER}
    assert "s0: 2,000 vs not reached (faster)" in text and "**helped**" in text
    for name in explore.FIGURES.values():
        assert (tmp_path / name).stat().st_size > 5_000 and f"]({name})" in text
    measures = json.loads((tmp_path / "measures.json").read_text())
    assert {m["buffer_steps"] for m in measures} == {160} and all(m["coverage_final"] > 0 for m in measures)


# ---- the command


def test_a_bad_scale_is_one_line_and_exit_2(capsys, tmp_path):
    assert main(["explore", "--scale", "nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["flightuq explore: error: --scale nope: must be one of quick, full or a study .toml file"]
    assert not (tmp_path / "x").exists()


def test_report_only_of_a_folder_without_runs_is_one_line_and_exit_2(capsys, tmp_path):
    assert main(["explore", "--report-only", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no run folders" in err[0]
    assert main(["explore", "--report-only", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_the_shipped_studies_plan_the_design():
    from flightuq.study.grid import load_plan
    from flightuq.workflows.explore import study_config

    full, quick = load_plan(study_config("full")), load_plan(study_config("quick"))
    assert len(full.runs) == 3 * 3 * 2 * 3 and len(quick.runs) == 4
    for plan in (full, quick):
        for r in plan.runs:
            a = r.config.agent
            assert (
                r.config.stop_on_runaway and a.lambda_e_schedule == "exp" and a.lambda_e_decay_steps == 2500
            )
            assert load_scenario(r.config.scenario).reward.heading_weight == 0.0
    assert {r.name.split(",")[0] for r in full.runs} == {
        "scenario=sparse-0.5",
        "scenario=sparse-2",
        "scenario=sparse-3",
    }


def test_a_corrupt_sweep_summary_is_one_line_naming_the_file(tmp_path):
    from flightuq.errors import ConfigError
    from flightuq.workflows import explore

    (tmp_path / "summary.json").write_text('{"scenario=sparse-1": {"status": "done"}')  # cut off
    with pytest.raises(ConfigError, match=r"summary\.json: not a sweep summary") as e:
        explore._study_text(tmp_path)
    assert "\n" not in str(e.value)
    (tmp_path / "summary.json").write_text('{"scenario=sparse-1": {"status": "done"}}')
    assert explore._study_text(tmp_path)[2] == {"scenario=sparse-1": "done"}
