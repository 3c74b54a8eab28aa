"""The study's report on synthetic run folders whose answers are known: finding 1 holds, 2 does not, 3 is
inconclusive (and 4 and 5 hold, 6 is not run); figures are non-empty PNGs drawn from the data given; fields
from kept checkpoints equal the snapshots a run wrote; runaways count as divergence."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import matplotlib.image
import numpy as np
import pytest
import torch

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.runaway import q_bounds
from flightuq.episodes.fields import UncertaintyField, save_field
from flightuq.scenario import load_scenario
from flightuq.study import figures
from flightuq.study.data import FieldSnapshot, StudyData, load_runs
from flightuq.study.field_snapshots import fill_fields
from flightuq.study.findings import all_findings, episode_outcome, finding_2, finding_5, finding_6, smooth
from flightuq.study.grid import RunSpec
from flightuq.study.runaway_flags import first_runaway, returns_of
from flightuq.study.runs import execute
from flightuq.study.verdicts import (
    AGAINST,
    HELD,
    INCONCLUSIVE,
    NOT_HELD,
    NOT_RUN,
    SUPPORTS,
    UNCLEAR,
    aggregate,
)
from flightuq.workflows.reproduce import ReproduceOptions, reproduce

torch.set_num_threads(1)

TOTAL = 100_000
STEPS = np.arange(1_000, TOTAL + 1, 1_000)
FIELD_STEPS = (20_000, 40_000, 60_000, 80_000)
LAT, LON = np.linspace(-0.5, 0.5, 11), np.linspace(-0.5, 3.5, 21)
LAMBDAS = (0.0, 1e-2, 1e-3, 1e-4)
# u_e at the first snapshot: a function of latitude only; the goal (lon 0, westward) varies with longitude.
U = np.broadcast_to((1.0 + LAT**2)[:, None], (len(LAT), len(LON))).copy()
NEAR_GOAL = np.broadcast_to(1.0 - (LON - LON.min()) / np.ptp(LON), U.shape)


def u_e_curve(tau: float, seed: int) -> np.ndarray:
    """A batch-u_e curve peaking at `tau` (x e^(1 - x)), scaled per seed."""
    x = STEPS / tau
    return 0.04 * (1 + 0.1 * seed) * x * np.exp(1 - x)


def second_field(lam: float, seed: int) -> np.ndarray | None:
    """u_e at the second snapshot. Agent+0 loses 0.3 where the goal is near (rank-unrelated to U); the
    lambda_e > 0 agents: seed 0 lose half of U's excess (all where U was high, but little in total), seed 1
    the same as Agent+0, seed 2 has no snapshot."""
    if lam == 0 or seed == 1:
        return U - 0.3 * NEAR_GOAL
    return U - 0.5 * (U - 1.0) if seed == 0 else None


def write_run(
    root: Path, key: str, lam: float, seed: int, *, q_mean: float = 50.0, runaway_at: int | None = None
) -> Path:
    folder = root / key
    (folder / "fields").mkdir(parents=True)
    config = TrainConfig(
        total_steps=TOTAL, agent=AgentConfig(lambda_e=lam, seed=seed, lambda_e_decay_steps=TOTAL // 10)
    )
    (folder / "config.json").write_text(json.dumps(config.to_dict()))
    (folder / "scenario.json").write_text(json.dumps(load_scenario("paper").to_dict()))
    curve = u_e_curve(50_000 if lam == 0 else 10_000, seed)
    records = [
        {
            "step": int(s),
            "u_e": float(u),
            "lambda_e": lam * math.exp(-s / (TOTAL // 10)),
            "q_mean": 1e6 if runaway_at is not None and s >= runaway_at else q_mean,
            "success_rate": 1.0,
        }
        for s, u in zip(STEPS, curve, strict=True)
    ]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    final = {
        "step": TOTAL,
        "success_rate": 1.0,
        "detection_rate": 0.0,
        "mean_decisions": 340.0,
        "episodes": 100,
    }
    (folder / "evals.jsonl").write_text(json.dumps(final) + "\n")
    later = second_field(lam, seed)
    for step, u in (
        (FIELD_STEPS[0], U),
        (FIELD_STEPS[1], later),
        (FIELD_STEPS[2], later),
        (FIELD_STEPS[3], later),
    ):
        if u is not None:
            field = UncertaintyField(LAT, LON, np.zeros(1), u, 2 * u)  # as the trainer writes it
            save_field(folder / "fields" / f"step-{step}.npz", field, {"step": step}, step=np.int64(step))
    return folder


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("study")
    for lam in LAMBDAS:
        for seed in (0, 1, 2):
            write_run(root, f"agent{lam:g}-seed{seed}", lam, seed)
    write_run(root, "lambda1-seed0", 1.0, 0, runaway_at=50_000)  # finite, but far past the returns' range
    return root


def study_of(root: Path) -> StudyData:
    return StudyData(load_runs(root), FIELD_STEPS)


def test_findings_on_synthetic_data_have_the_known_answers(synthetic):
    study = study_of(synthetic)
    assert len(study.main) == 12 and [r.key for r in study.lambda_one] == ["lambda1-seed0"]
    v = {x.finding: x for x in all_findings(study, None, "deployment not asked for")}
    # 2: two seeds with both snapshots, 5: one lambda_e = 1 run: under three seeds a CI is no CI.
    assert {n: x.status for n, x in v.items()} == {
        1: HELD,
        2: INCONCLUSIVE,
        3: INCONCLUSIVE,
        4: HELD,
        5: INCONCLUSIVE,
        6: NOT_RUN,
    }
    fall = v[1].evidence[0]
    assert fall.interval.agents == 3 and fall.says == HELD and fall.interval.high < math.log(0.8)
    # Seeds scale each curve alike, so every seed's log fall-time ratio is the same: a point CI.
    assert fall.interval.low == pytest.approx(fall.interval.high)
    assert v[4].evidence[0].n_text() == "n = 3 seeds × 100 episodes"
    # Agent+0's three seeds are one configuration: their lowest and highest fall times bound the noise.
    assert fall.noise is not None and fall.noise >= 0
    assert dict(v[1].per_seed) == {0: SUPPORTS, 1: SUPPORTS, 2: SUPPORTS}
    assert dict(v[2].per_seed) == {0: AGAINST, 1: AGAINST}  # seed 2's Agent-3 has no second snapshot
    assert dict(v[3].per_seed) == {0: SUPPORTS, 1: AGAINST, 2: UNCLEAR}
    ratio_0 = next(m for m in v[2].measures if m.name.startswith("Agent+0"))
    expected = (U - 0.3 * NEAR_GOAL).mean() / U.mean()
    assert ratio_0.values == pytest.approx((expected,) * 3) and ratio_0.paper == 0.37
    assert v[5].details[0].startswith("seed 0: ran away at step 50000")


def test_report_states_verdicts_numbers_and_seeds_and_draws_the_figures(synthetic, tmp_path):
    out = tmp_path / "report"
    report = reproduce(ReproduceOptions(report_only=synthetic, out=out, deploy=False), say=lambda _: None)
    text = report.read_text()
    for line in ("### Finding 1: held", "### Finding 2: inconclusive", "### Finding 3: inconclusive"):
        assert line in text
    assert "(95% CI, n = 3 seeds)" in text and "two identical configurations differ by up to" in text
    assert "| 1 | with lambda_e > 0 the batch u_e peaks earlier" in text and "3 of 3 seeds support" in text
    assert "0 of 2 seeds support, 2 contradict" in text and "1 of 3 seeds support, 1 contradict" in text
    assert "paper 0.37" in text and "Likely reason:" in text
    assert "no field snapshot or kept checkpoint near step(s) [40000, 60000, 80000]" in text
    assert json.loads((out / "verdicts.json").read_text())[1]["status"] == INCONCLUSIVE
    for name in ("figure-1.png", "figure-2.png", "figure-3.png", "figure-extended.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        pixels = matplotlib.image.imread(out / name)
        assert pixels.ndim == 3 and pixels[..., :3].std() > 0.05  # not a blank canvas
    # The same series in the Rerun recording.
    from support.readback import Recording

    rec = Recording(out / "study.rrd")
    steps, values = rec.scalars("/train/other/u_e_Agent0_seed1", timeline="train_step")
    np.testing.assert_array_equal(steps, STEPS)
    np.testing.assert_allclose(values, u_e_curve(50_000, 1))
    assert "/fields/u_e_Agent-3_seed0" in rec.entities()


def test_figures_draw_the_data_they_are_given(synthetic, tmp_path):
    study = study_of(synthetic)
    one = figures.figure_1(study, tmp_path / "f1.png")
    steps, mean, low, high = one.data["u_e 0"]
    base = smooth(u_e_curve(50_000, 0))
    np.testing.assert_array_equal(steps, STEPS)
    np.testing.assert_allclose(mean, base * 1.1)  # seeds scaled by 1.0, 1.1, 1.2
    np.testing.assert_allclose(low, base) and np.testing.assert_allclose(high, base * 1.2)
    np.testing.assert_allclose(one.data["lambda_e 0.001"][1], 1e-3 * np.exp(-STEPS / 10_000))
    three = figures.figure_3(study, tmp_path / "f3.png")
    assert three.data["seed"] == 0
    np.testing.assert_array_equal(three.data[f"0@{FIELD_STEPS[0]}"], U)
    np.testing.assert_array_equal(three.data[f"0.001@{FIELD_STEPS[1]}"], second_field(1e-3, 0))
    # Other data, another picture.
    run = study.agents()[1e-3][0]
    run.fields[FIELD_STEPS[1]] = FieldSnapshot(FIELD_STEPS[1], LAT, LON, U[::-1].copy(), U)
    figures.figure_3(study, tmp_path / "f3b.png")
    assert (tmp_path / "f3.png").read_bytes() != (tmp_path / "f3b.png").read_bytes()


def test_figures_state_n_and_draw_on_every_panel(synthetic, tmp_path):
    study = study_of(synthetic)
    one = figures.figure_1(study, tmp_path / "f1.png")
    top, bottom = one.data["axes"]
    assert top["artists"] > 0 and bottom["artists"] > 0
    assert "n = 3 seeds" in top["title"] and "Agent+0 (n = 3 seeds)" in top["legend"]
    # Agent+0 peaks at 50 k, the others at 10 k: its curve stays above the shared level longer.
    assert one.data["fall 0"] > one.data["fall 0.001"]
    three = figures.figure_3(study, tmp_path / "f3.png")
    panels = three.data["axes"]
    assert len(panels) == 2 * (len(FIELD_STEPS) + 1)
    # Seed 0's Agent-3 has all four snapshots; the reduction maps sit at the end of each row.
    assert all(p["artists"] > 0 for p in panels if "no snapshot" not in p["title"])
    assert "n = 3 seeds" in panels[0]["suptitle"] and "reduction" in panels[-1]["title"]
    shown = [three.data[k] for k in three.data if "@" in k]
    values = np.concatenate([v[v > 0] for v in shown])
    assert three.data["scale"] == pytest.approx(tuple(np.percentile(values, [2, 98])))
    np.testing.assert_allclose(three.data["drop 0.001"], U - second_field(1e-3, 0))
    extended = figures.figure_extended(study.lambda_one, tmp_path / "fx.png")
    assert "n = 1 runs" in extended.data["axes"][0]["title"]
    assert all(p["artists"] > 0 for p in extended.data["axes"])
    assert figures.has_series(study.lambda_one) and not figures.has_series([])


@pytest.mark.parametrize(
    ("agent_3", "agent_0", "expected"),
    [
        (0.19, 0.37, SUPPORTS),  # the paper's numbers
        (1.15, 1.62, AGAINST),  # both rose: slower growth is not the claimed reduction
        (0.60, 0.62, UNCLEAR),  # both fell, about alike
    ],
)
def test_finding_2_needs_a_reduction_faster_than_agent_0s(synthetic, agent_3, agent_0, expected):
    study = study_of(synthetic)
    agents = study.agents()
    for lam, ratio in ((1e-3, agent_3), (0.0, agent_0)):
        run = agents[lam][0]
        run.fields[FIELD_STEPS[1]] = FieldSnapshot(FIELD_STEPS[1], LAT, LON, ratio * U, U)
    assert finding_2(study).per_seed[0] == expected


@pytest.mark.parametrize(
    ("agent_3", "expected"),
    [
        ((0.15, 0.19, 0.22), HELD),  # well under 0.75x Agent+0's 0.37 on every seed
        ((0.15, 0.19, 0.60), INCONCLUSIVE),  # two seeds support, one does not: the CI straddles 0.75x
        ((0.60, 0.62, 0.65), NOT_HELD),  # a reduction, but by about Agent+0's: the CI lies above 0.75x
    ],
)
def test_finding_2_judges_the_ci_over_seeds_against_its_threshold(synthetic, agent_3, expected):
    study = study_of(synthetic)
    agents = study.agents()
    for seed in (0, 1, 2):
        for lam, ratio in ((1e-3, agent_3[seed]), (0.0, 0.37)):
            agents[lam][seed].fields[FIELD_STEPS[1]] = FieldSnapshot(FIELD_STEPS[1], LAT, LON, ratio * U, U)
    verdict = finding_2(study)
    relative = verdict.evidence[1]
    assert relative.interval.agents == 3 and verdict.status == expected
    assert relative.interval.estimate == pytest.approx(np.mean(np.log(np.array(agent_3) / 0.37)))
    if expected == INCONCLUSIVE:
        assert relative.interval.low < np.log(0.75) < relative.interval.high
        assert sum(v == SUPPORTS for v in verdict.per_seed.values()) == 2  # a 2/3 majority, no longer held


def test_aggregation_needs_two_thirds_of_the_seeds():
    assert aggregate({0: SUPPORTS}) == HELD and aggregate({0: AGAINST}) == NOT_HELD
    assert aggregate({0: SUPPORTS, 1: SUPPORTS, 2: AGAINST}) == HELD
    assert aggregate({0: SUPPORTS, 1: AGAINST, 2: UNCLEAR}) == INCONCLUSIVE
    assert aggregate({0: SUPPORTS, 1: UNCLEAR}) == INCONCLUSIVE and aggregate({}) == INCONCLUSIVE


def test_an_old_runs_runaway_is_the_agents_bound_on_its_metrics_the_trainer_flag_decides_where_present():
    returns = returns_of(load_scenario("paper").to_dict(), 0.99, "run")  # returns in [-200, 200]
    bounds = q_bounds(returns, lambda_e=0.0)  # no bonus, no entropy term: [-600, 600]
    assert (bounds.q_low, bounds.q_high) == pytest.approx((-600.0, 600.0))
    old = [{"step": 1, "q_mean": 590.0, "lambda_e": 0.0}, {"step": 2, "q_mean": 2.4e6, "lambda_e": 0.0}]
    found = first_runaway(old, returns)
    assert found["step"] == 2 and found["source"] == "study" and found["what"].startswith("mean Q 2.4e+06")
    assert first_runaway(old[:1], returns) is None and first_runaway(old, None) is None  # no scenario
    flagged = [
        {"step": 1, "q_mean": 2.4e6, "runaway": False},
        {"step": 2, "q_mean": 9.0, "u_e": 5.0, "runaway": True, "q_low": 0.0, "q_high": 1.0, "u_e_high": 1.0},
    ]
    found = first_runaway(flagged, returns)
    assert found["source"] == "trainer" and found["step"] == 2 and found["what"] == "mean Q 9 outside [0, 1]"


def test_lambda_one_share_of_failed_runs_decides_finding_5(synthetic, tmp_path):
    for seed in (1, 2):
        write_run(tmp_path, f"lambda1-seed{seed}", 1.0, seed)
    runs = load_runs(synthetic) + load_runs(tmp_path)
    verdict = finding_5(StudyData(runs, FIELD_STEPS))
    assert dict(verdict.per_seed) == {0: SUPPORTS, 1: AGAINST, 2: AGAINST} and verdict.status == INCONCLUSIVE


def test_fields_from_kept_checkpoints_equal_the_snapshots_the_run_wrote(tmp_path):
    config = TrainConfig(
        num_envs=4,
        total_steps=400,
        log_interval=100,
        checkpoint_interval=200,
        field_steps=(200, 400),
        progress=False,
        agent=AgentConfig(ensemble_size=2, hidden_sizes=(16, 16), batch_size=32, learning_starts=100),
    )
    folder = tmp_path / "runs" / "tiny"
    execute(RunSpec("main", "tiny", config), folder)
    written = {p.name: FieldSnapshot.load(p) for p in (folder / "fields").iterdir()}
    for p in (folder / "fields").iterdir():
        p.unlink()
    (run,) = load_runs(tmp_path)
    cache = tmp_path / "cache"
    assert fill_fields(run, (200, 400, 10_000), cache, say=lambda _: None) == [10_000]  # no checkpoint there
    assert sorted(p.name for p in cache.iterdir()) == ["step-200.npz", "step-400.npz"]
    for step in (200, 400):
        np.testing.assert_allclose(run.fields[step].u_e, written[f"step-{step}.npz"].u_e, rtol=1e-6)
        np.testing.assert_allclose(run.fields[step].u_a, written[f"step-{step}.npz"].u_a, rtol=1e-6)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scale", "huge"], "--scale huge: must be one of quick, paper, paper-1m or a study .toml file"),
        (["--report-only", "no/such/sweep"], "--report-only no/such/sweep: no such folder"),
    ],
)
def test_reproduce_user_errors_are_one_line_and_exit_2(tmp_path, capsys, args, message):
    from flightuq.cli import main

    assert main(["reproduce", *args, "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "out").exists()


def test_the_shipped_study_configs_plan_the_papers_design(tmp_path):
    from flightuq.resources import bundled_dir
    from flightuq.study.grid import load_plan
    from flightuq.study.seed_axis import seeded_config
    from flightuq.study.settings import StudySettings

    for scale, seeds, steps in (("quick", 1, 40_000), ("paper", 3, 200_000), ("paper-1m", 3, 1_000_000)):
        plan = load_plan(seeded_config(bundled_dir("studies") / f"{scale}.toml", None, tmp_path / scale))
        main_runs = [r for r in plan.runs if r.group == "main"]
        assert sorted({r.config.agent.lambda_e for r in main_runs}) == [0.0, 1e-4, 1e-3, 1e-2]
        assert len({r.config.agent.seed for r in main_runs}) == seeds
        assert {r.config.total_steps for r in main_runs} == {steps}
        settings = StudySettings.from_table(plan.study, scale)
        assert main_runs[0].config.field_steps == settings.field_steps  # the snapshots the report reads
        assert any(r.config.agent.lambda_e == 1.0 for r in plan.runs if r.group == "lambda1")
        if scale != "paper":  # the 2-hour scale has no extended grid
            assert {r.config.agent.target_rule for r in plan.runs} == {"pair_min", "mean"}
            assert max(r.config.agent.lambda_e for r in plan.runs) == 100.0
    # The paper scale's replicates: Agent+0 at two more seeds, alike but for the seed (one design with main).
    plan = load_plan(seeded_config(bundled_dir("studies") / "paper.toml", None, tmp_path / "p"))
    replicates = [r for r in plan.runs if r.group == "replicates"]
    assert {(r.config.agent.lambda_e, r.config.agent.seed) for r in replicates} == {(0.0, 3), (0.0, 4)}
    main = next(r for r in plan.runs if r.group == "main" and r.config.agent.lambda_e == 0.0)
    assert replicates[0].config.to_dict() | {"agent": None} == main.config.to_dict() | {"agent": None}


def test_the_study_recording_is_skipped_without_the_recording_package_only(tmp_path, monkeypatch):
    """Without rerun-sdk the report goes on and says why; any other error in recording is not swallowed."""
    import sys

    from flightuq.study.study_recording import record_study

    with monkeypatch.context() as m:
        m.setitem(sys.modules, "flightuq.recording", None)  # as if its import failed
        files, why = record_study(StudyData([], ()), tmp_path, "rec")
    assert files == [] and why.startswith("ModuleNotFoundError: ") and "\n" not in why
    with pytest.raises(AttributeError):
        record_study(None, tmp_path, "rec")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_finding_3_says_so_when_no_agents_u_e_fell(synthetic):
    """Where every lambda_e > 0 agent's field-mean u_e rose there is no reduction to locate: inconclusive,
    and the report says that (not that a pair of agents is missing)."""
    study = study_of(synthetic)
    for lam, runs in study.agents().items():
        for run in runs.values():
            if lam > 0:
                run.fields[FIELD_STEPS[1]] = FieldSnapshot(FIELD_STEPS[1], LAT, LON, 1.2 * U, U)
    verdict = next(v for v in all_findings(study, None) if v.finding == 3)
    assert verdict.status == INCONCLUSIVE and verdict.evidence == ()
    assert verdict.note.startswith(
        f"the field-mean u_e of no lambda_e > 0 agent fell from step {FIELD_STEPS[0]} to {FIELD_STEPS[1]} (0 of 9"
    )


def flown(outcome: str, controllers: str) -> SimpleNamespace:
    """A monitored episode: its outcome and the controller of each decision (p policy, h heuristic)."""
    names = {"p": "policy", "h": "descend-uncertainty"}
    return SimpleNamespace(index=0, outcome=outcome, controller=[names[c] for c in controllers])


def test_finding_6_judges_the_engaged_episodes_and_counts_failures_without_engaging():
    """A detected episode in which the monitor never engaged is no engaged episode: with none engaged the
    finding is inconclusive and says how many failed unwatched; over three seeds of engaged episodes that
    handed over and back and reached the goal it holds; one seed of them is no CI."""
    quiet = {seed: [flown("success", "pppp")] * 4 + [flown("detected", "ppp")] for seed in (0, 1, 2)}
    verdict = finding_6(quiet)
    assert episode_outcome(flown("detected", "ppp")) == UNCLEAR
    assert verdict.status == INCONCLUSIVE and verdict.evidence == ()
    assert (
        verdict.note
        == "the monitor engaged on none of 15 episodes (3 seeds x 5); 3 of them failed with the policy flying"
    )

    engaged = {seed: [flown("success", "phhpp")] * 3 + [flown("detected", "ppp")] for seed in (0, 1, 2)}
    held = finding_6(engaged)
    share = held.evidence[0]
    assert held.status == HELD and share.interval.estimate == 1.0 and share.interval.agents == 3
    assert episode_outcome(flown("success", "phhh")) == AGAINST  # never handed back
    assert episode_outcome(flown("detected", "phpp")) == AGAINST  # handed over, then failed
    assert finding_6({0: engaged[0]}).status == INCONCLUSIVE


def test_an_extended_grid_effect_must_exceed_what_two_lambda_0_seeds_differ_by(tmp_path):
    """The run-mean u_e ratio of a lambda_e > 0 run to its seed's lambda_e = 0 run counts as an effect only
    beyond 1.5x and beyond the largest ratio between two lambda_e = 0 seeds (their noise floor)."""
    from flightuq.study.extended import grid_rows, mean_u_e_ratio

    def scale_u_e(folder: Path, factor: float) -> None:
        records = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        lines = [json.dumps({**r, "u_e": r["u_e"] * factor}) for r in records]
        (folder / "metrics.jsonl").write_text("\n".join(lines) + "\n")

    write_run(tmp_path, "a0-s0", 0.0, 0)
    scale_u_e(write_run(tmp_path, "a2-s0", 1e-2, 0), 6.0)  # ~2x seed 0's lambda_e = 0
    rows = {r.run.key: r for r in grid_rows(study_of(tmp_path))}
    effect = rows["a2-s0"].effect
    assert effect is not None and effect > 1.5 and rows["a2-s0"].noise is None and rows["a2-s0"].effect_seen

    scale_u_e(write_run(tmp_path, "a0-s1", 0.0, 1), 3.0)  # a second lambda_e = 0 seed, 3.3x the first
    runs = {r.key: r for r in load_runs(tmp_path)}
    noise = mean_u_e_ratio(runs["a0-s1"], runs["a0-s0"])
    assert noise > effect
    row = {r.run.key: r for r in grid_rows(study_of(tmp_path))}["a2-s0"]
    assert row.effect == pytest.approx(effect) and row.noise == pytest.approx(noise) and not row.effect_seen


def test_a_report_built_elsewhere_reads_the_studys_own_evaluations_and_flies_only_what_changed(tmp_path):
    from flightuq.run_files import MODEL_FILE
    from flightuq.study.data import RunData
    from flightuq.study.final_flights import final_evaluations

    # Not a loadable model: a run the cache does not cover would fail to fly.
    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / MODEL_FILE).write_bytes(b"not a model " + name.encode())
        runs.append(RunData(f"runs/main/{name}", {}, [], folder=tmp_path / name))
    own = tmp_path / "study-report-cache"
    own.mkdir()
    for run in runs:
        stat = (run.folder / MODEL_FILE).stat()
        want = {"model": [stat.st_size, stat.st_mtime_ns], "episodes": 5, "jsbsim_episodes": 0, "seed": 7}
        results = {"kinematic": {"success_rate": 0.8 if run.folder.name == "a" else 0.4}}
        (own / f"runs__main__{run.folder.name}.json").write_text(
            json.dumps({"want": want, "results": results})
        )
    elsewhere = tmp_path / "elsewhere"
    common = {"episodes": 5, "jsbsim_episodes": 0, "seed": 7, "workers": 1, "say": lambda _: None}
    final_evaluations(runs, set(), elsewhere, also_from=own, **common)
    assert [r.final["kinematic"]["success_rate"] for r in runs] == [0.8, 0.4]
    assert sorted(p.name for p in elsewhere.iterdir()) == ["runs__main__a.json", "runs__main__b.json"]
    # Other episode counts are another evaluation: the cache does not stand in for it.
    from flightuq.errors import ConfigError

    with pytest.raises(ConfigError, match="a: not a flightuq run folder"):  # it tried to fly run a
        final_evaluations(runs, set(), tmp_path / "other", also_from=own, **{**common, "episodes": 6})
