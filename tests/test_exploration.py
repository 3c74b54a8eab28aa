"""The exploration study (flightuq/study/exploration.py, flightuq explore): the measures on hand-made evaluations
(censoring), the verdict rules on constructed inputs, the position reconstruction behind the coverage against
positions flown, the report from hand-made run folders, and the command's bad input."""

from __future__ import annotations

import json
import math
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


def test_a_cell_verdict_is_the_ci_of_the_log_step_ratio_against_its_margins():
    def cell(pairs: dict, **kwargs) -> ex.CellVerdict:
        return ex.cell_verdict(1.0, 10.0, "pair_min", pairs, budget=6000, **kwargs)

    helped = cell({0: (2000, 4000), 1: (2000, 4000), 2: (3000, 6000)})  # half the steps on every seed
    assert helped.status == ex.HELPED and helped.steps_ci.high == pytest.approx(np.log(0.5))
    assert (helped.faster, helped.slower) == (3, 0)
    hurt = cell({0: (None, 3000), 1: (6000, 3000), 2: (4000, 2000)})  # not reached counts at the budget
    assert hurt.status == ex.HURT and hurt.steps_ci.low == pytest.approx(np.log(2.0))
    same = cell({0: (3000, 3000), 1: (3100, 3000), 2: (2900, 3000)})
    assert same.status == ex.NO_EFFECT
    # Two seeds twice as fast, one twice as slow: the CI runs from log 0.5 to log 2, across both margins.
    straddles = cell({0: (2000, 4000), 1: (2000, 4000), 2: (4000, 2000)})
    assert straddles.steps_ci.low < np.log(0.75) < -np.log(0.75) < straddles.steps_ci.high
    assert straddles.status == ex.INCONCLUSIVE and straddles.faster == 2  # a majority of seeds, no verdict
    few = cell({0: (2000, 4000), 1: (2000, 4000)})  # two seeds: no CI to speak of
    assert few.status == ex.INCONCLUSIVE
    # Neither arm reached 90 % on seeds 1 and 2: their ratio is unknown, not 1, so one seed is left to tell.
    censored = cell({0: (2000, 4000), 1: (None, None), 2: (None, None)})
    assert censored.status == ex.INCONCLUSIVE and censored.steps_ci.agents == 1
    assert cell({0: (None, None)}).steps_ci is None
    assert ex.cell_verdict(1.0, 1.0, "mean", {}).status == ex.INCONCLUSIVE
    areas = cell(
        {0: (2000, 4000), 1: (2000, 4000), 2: (2000, 4000)},
        areas={0: (0.8, 0.5), 1: (0.7, 0.5), 2: (0.9, 0.5)},
        episodes=60,
    )
    assert areas.area_status == ex.HELPED and areas.area_ci.estimate == pytest.approx(0.3)
    assert areas.area_ci.n == 3 * 60


def test_the_success_area_counts_a_runaways_missing_evaluations_as_zero():
    evals = _evals((1000, 0.5), (2000, 1.0))
    assert ex.success_area(evals, 1000, 4000, stopped=False) == pytest.approx(0.75)
    assert ex.success_area(evals, 1000, 4000, stopped=True) == pytest.approx(1.5 / 4)
    assert ex.success_area([], 1000, 4000, stopped=False) is None


def _cell(status: str, distance: float = 1.0) -> ex.CellVerdict:
    return ex.CellVerdict(distance, 10.0, "pair_min", status)


def test_distance_and_overall_verdicts():
    assert ex.distance_verdict([_cell(ex.HELPED), _cell(ex.INCONCLUSIVE)]) == ex.HELPED
    assert ex.distance_verdict([_cell(ex.NO_EFFECT), _cell(ex.INCONCLUSIVE)]) == ex.INCONCLUSIVE
    assert ex.distance_verdict([_cell(ex.HELPED), _cell(ex.NO_EFFECT)]) == ex.HELPED
    assert ex.distance_verdict([_cell(ex.HELPED), _cell(ex.HURT)]) == ex.MIXED
    assert ex.distance_verdict([_cell(ex.HURT), _cell(ex.NO_EFFECT)]) == ex.HURT
    assert ex.distance_verdict([_cell(ex.NO_EFFECT)]) == ex.NO_EFFECT
    h, n, x, m = ex.HELPED, ex.NO_EFFECT, ex.HURT, ex.MIXED
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: n}) == ex.CLAIM_HELD
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: x}) == ex.CLAIM_INCONCLUSIVE  # hurt somewhere
    assert ex.overall_verdict({0.5: h, 1.0: h, 3.0: m}) == ex.CLAIM_INCONCLUSIVE
    assert ex.overall_verdict({0.5: h, 1.0: n, 3.0: n}) == ex.CLAIM_INCONCLUSIVE  # not a majority
    assert ex.overall_verdict({0.5: n, 1.0: x, 3.0: n}) == ex.CLAIM_NOT_HELD
    assert ex.overall_verdict({0.5: n, 1.0: x, 3.0: m}) == ex.CLAIM_INCONCLUSIVE  # it helped somewhere
    assert ex.overall_verdict({0.5: n, 2.0: ex.INCONCLUSIVE}) == ex.CLAIM_INCONCLUSIVE
    assert ex.overall_verdict({}) == ex.CLAIM_INCONCLUSIVE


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
        scenario=scenario,
        total_steps=3000,
        eval_interval=1000,
        eval_episodes=20,
        agent=AgentConfig(lambda_e=lam, seed=seed),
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
    for seed in (0, 1, 2, 3):  # seed 3: a replicate of the control only
        # Evaluations as a vector env leaves them: past the due step by a few env steps, by seed.
        late = (seed * 3, seed * 7 % 8, seed)
        control = [(1000 + late[0], 0.0), (2000 + late[1], 0.5), (3000 + late[2], 0.5 + 0.1 * seed)]
        _run_folder(tmp_path, "sparse-1", 0.0, seed, _evals(*control), flown)
        if seed < 3:
            bonus = [(1000 + late[2], 0.2), (2000 + late[0], 0.9), (3000 + late[1], 1.0)]
            _run_folder(tmp_path, "sparse-1", 10.0, seed, _evals(*bonus), flown)
    report = explore.build_report(tmp_path, tmp_path, say=lambda _line: None)
    text = report.read_text()
    verdicts = json.loads((tmp_path / "verdicts.json").read_text())
    assert verdicts["by_distance"] == {"1": ex.HELPED} and verdicts["overall"] == ex.CLAIM_HELD
    assert verdicts["cells"][0]["per_seed"]["0"] == {"with": 2000, "without": None, "says": ex.FASTER}
    assert "s0: 2,000 vs not reached (faster)" in text and "**helped**" in text
    # The control's four seeds (three paired, one replicate) end at 50, 60, 70 and 80 %: areas 1/3 to 0.43.
    # None of them reached 90 %: their steps cannot tell two seeds apart (None, not a spread of 0).
    assert verdicts["noise"] == [
        {"distance_deg": 1.0, "rule": "pair_min", "seeds": 4, "log_steps": None, "area": pytest.approx(0.1)}
    ]
    assert "| 1° | pair_min | 4 | none reached 90 % | 0.100 |" in text
    assert verdicts["cells"][0]["area_ci"]["n"] == 3 * 3 * 20  # seeds x evaluations x episodes
    for name in explore.FIGURES.values():
        assert (tmp_path / name).stat().st_size > 5_000 and f"]({name})" in text
    measures = json.loads((tmp_path / "measures.json").read_text())
    assert {m["buffer_steps"] for m in measures} == {160} and all(m["coverage_final"] > 0 for m in measures)


def test_the_success_band_is_over_seeds_at_the_nominal_steps_not_the_union_of_flown_steps(tmp_path):
    from flightuq.study.data import load_runs
    from flightuq.study.exploration_figures import success_band

    flown = _flown("sparse-1", n=2, steps=10)
    offsets = {0: 0, 1: 6, 2: 7}  # num_envs steps past the due step: 1000 / 1006 / 1007
    for seed, late in offsets.items():
        evals = [{"step": step + late, "success_rate": 0.1 * seed + step / 10_000} for step in (1000, 2000)]
        if seed == 2:  # a run written by the trainer that records the due step
            evals = [{**e, "due_step": e["step"] - late} for e in evals]
        _run_folder(tmp_path, "sparse-1", 0.0, seed, evals, flown)
    measures = [ex.measure_run(r, ex.read_observations(r.folder)) for r in load_runs(tmp_path)]
    assert {m.eval_steps for m in measures} == {(1000, 2000)}
    steps, median, low, high = success_band(measures, band=(0.0, 1.0))
    # One x per evaluation, each the median over the three seeds (a union of the flown steps would give six
    # x, each one seed's value, and a band of triangles between them).
    np.testing.assert_array_equal(steps, [1000, 2000])
    np.testing.assert_allclose(median, [0.2, 0.3])
    np.testing.assert_allclose(low, [0.1, 0.2]) and np.testing.assert_allclose(high, [0.3, 0.4])
    # The figure's band: the quartiles over the seeds (linear interpolation between the three values).
    _, _, low, high = success_band(measures)
    np.testing.assert_allclose(low, [0.15, 0.25]) and np.testing.assert_allclose(high, [0.25, 0.35])


def test_the_success_figure_states_n_and_draws_every_panel(tmp_path):
    from flightuq.study.data import load_runs
    from flightuq.study.exploration_figures import steps_figure, success_figure

    flown = _flown("sparse-1", n=2, steps=10)
    for seed in (0, 1, 2):
        for lam in (0.0, 10.0):
            _run_folder(tmp_path, "sparse-1", lam, seed, _evals((1000, 0.5), (2000, 1.0), (3000, 1.0)), flown)
    measures = [ex.measure_run(r, ex.read_observations(r.folder)) for r in load_runs(tmp_path)]
    (panel,) = success_figure(measures, tmp_path / "s.png").data["axes"]
    assert panel["artists"] > 0 and "λe=0 (n=3)" in panel["legend"] and "pair_min" in panel["title"]
    assert "3 seeds in all" in panel["suptitle"] and "20 episodes per evaluation" in panel["suptitle"]
    import dataclasses

    both = [*measures, *(dataclasses.replace(m, rule="mean") for m in measures)]
    panels = success_figure(both, tmp_path / "s2.png").data["axes"]  # a row per target rule
    assert [p["title"] for p in panels] == ["goal 1° west, pair_min", "goal 1° west, mean"]
    assert all(p["artists"] > 0 and "λe=10 (n=3)" in p["legend"] for p in panels)
    (steps,) = steps_figure(measures, tmp_path / "t.png").data["axes"]
    assert steps["artists"] > 0 and "n = 3 seeds" in steps["title"]


def test_the_nominal_step_is_the_due_step_else_the_flown_step_floored_to_the_interval():
    from flightuq.study.data import nominal_step

    assert nominal_step({"step": 3007, "due_step": 3000}, 1000) == 3000
    assert nominal_step({"step": 3007}, 1000) == 3000 and nominal_step({"step": 3000}, 1000) == 3000
    assert nominal_step({"step": 3999}, 1000) == 3000  # num_envs <= interval: never a later multiple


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


def test_the_shipped_studies_plan_the_design(tmp_path, capsys):
    from flightuq.study.grid import load_plan
    from flightuq.study.seed_axis import seeded_config
    from flightuq.workflows.explore import study_config

    full = load_plan(seeded_config(study_config("full"), None, tmp_path / "full"))
    quick = load_plan(study_config("quick"))
    replicates = [r for r in full.runs if r.group == "replicates"]
    assert len(full.runs) == 2 * 3 * 2 * 8 + len(replicates) and len(quick.runs) == 4
    # The noise floor: lambda_e = 0 at two more seeds, per rung and rule, alike but for the seed.
    assert len(replicates) == 2 * 2 * 2 and {r.config.agent.lambda_e for r in replicates} == {0.0}
    assert {r.config.agent.seed for r in replicates} == {8, 9}
    for plan in (full, quick):
        for r in plan.runs:
            a = r.config.agent
            assert (
                r.config.stop_on_runaway and a.lambda_e_schedule == "exp" and a.lambda_e_decay_steps == 2500
            )
            assert load_scenario(r.config.scenario).reward.heading_weight == 0.0
    assert {r.name.split(",")[0] for r in full.runs} == {"scenario=sparse-2", "scenario=sparse-3"}
    fewer = load_plan(seeded_config(study_config("full"), 3, tmp_path / "three"))
    assert {r.config.agent.seed for r in fewer.runs if r.group == "main"} == {0, 1, 2}
    assert {r.config.agent.seed for r in fewer.runs if r.group == "replicates"} == {3, 4}
    assert main(["explore", "--help"]) == 0
    assert f"full: {len(full.runs)} runs" in " ".join(capsys.readouterr().out.split())  # the help counts them


def test_a_corrupt_sweep_summary_is_one_line_naming_the_file(tmp_path):
    from flightuq.errors import ConfigError
    from flightuq.study.exploration_report import study_text

    (tmp_path / "summary.json").write_text('{"scenario=sparse-1": {"status": "done"}')  # cut off
    with pytest.raises(ConfigError, match=r"summary\.json: not a sweep summary") as e:
        study_text(tmp_path)
    assert "\n" not in str(e.value)
    (tmp_path / "summary.json").write_text('{"scenario=sparse-1": {"status": "done"}}')
    assert study_text(tmp_path)[2] == {"scenario=sparse-1": "done"}


def test_a_cell_under_three_seeds_prints_no_ci():
    """One or two seeds resample to themselves: the report gives the estimate and says there is no CI."""
    from flightuq.study.exploration_report import _ci
    from flightuq.study.statistics import hierarchical_bootstrap

    two = hierarchical_bootstrap([np.array([0.5]), np.array([1.5])])
    assert _ci(two, 200) == "+1.00 (n = 2 × 200: no CI under 3 seeds)"
    three = hierarchical_bootstrap([np.array([0.5]), np.array([1.5]), np.array([1.0])])
    assert _ci(three, 1).startswith("+1.00 [") and _ci(three, 1).endswith("(n = 3)")


def test_the_take_away_of_an_inconclusive_study_says_what_is_unsettled_not_that_it_was_mixed():
    from flightuq.study.exploration_report import _take_away

    def overall(by_distance: dict[float, str]) -> str:
        verdicts = ex.StudyVerdicts((), by_distance, ex.overall_verdict(by_distance), ())
        return next(line for line in _take_away([], verdicts) if line.startswith("Overall"))

    line = overall({2.0: ex.INCONCLUSIVE, 3.0: ex.HELPED})
    assert line.startswith("Overall inconclusive: at 2° the seeds' CIs straddle") and "helped at 3°" in line
    assert "hurt" not in line and "(none)" not in line
    assert "hurt or was mixed at 3°" in overall({2.0: ex.INCONCLUSIVE, 3.0: ex.HURT})
    mixed = overall({2.0: ex.HELPED, 3.0: ex.HURT})
    assert mixed.startswith("Overall the bonus helped at some goal distances (2°)") and "at 3°" in mixed


def test_the_noise_floor_of_steps_counts_not_reached_at_the_budget_where_any_seed_reached_it():
    def run(seed: int, to_target: int | None) -> ex.RunMeasures:
        return ex.RunMeasures(
            f"s{seed}", "sparse-2", 2.0, 1.0, 0.0, "mean", seed, 15_000, 15_000, 1000, to_target, None, 0.5,
            False, None, (1000,), (0.5,), None, None, 0, success_area=0.1 * seed,
        )  # fmt: skip

    (floor,) = ex.noise_floors([run(0, 5000), run(1, None), run(2, 10_000)])
    assert floor.log_steps == pytest.approx(math.log(15_000 / 5000)) and floor.area == pytest.approx(0.2)
    (floor,) = ex.noise_floors([run(0, None), run(1, None)])
    assert floor.log_steps is None and floor.seeds == 2
