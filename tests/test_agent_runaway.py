"""The runaway guard: the bounds of `flightuq.agent.runaway` by hand, a normal run inside them, a huge
exploration weight flagged (runaway.json, the summary, the progress line) and `--stop-on-runaway` stopping
with exit 3 and the last good checkpoint kept."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
import torch
from test_agent_training import tiny as training_run

from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.agent.config import TrainConfig
from flightuq.agent.runaway import QBounds, q_bounds, return_range
from flightuq.agent.train import Trainer, TrainingRunaway
from flightuq.agent.train_metrics import postfix
from flightuq.cli import main
from flightuq.scenario import load_scenario

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_paper_bounds_match_a_hand_computation():
    paper = load_scenario("paper")  # heading reward, success bonus 100, detection penalty 200 (expected)
    returns = return_range(paper, 0.99)
    # H = 1 / (1 - 0.99) = 100: heading [0, 100], bonus [0, 100] once, penalty [-200, 0] in expectation.
    assert returns.horizon == pytest.approx(100.0)
    assert (returns.low, returns.high) == pytest.approx((-200.0, 200.0))
    # Charged once or as its expectation, the penalty bounds the mean return alike.
    once = dataclasses.replace(
        paper, reward=dataclasses.replace(paper.reward, detection_penalty_charge="on_detection")
    )
    assert (return_range(once, 0.99).low, return_range(once, 0.99).high) == pytest.approx((-200.0, 200.0))
    assert return_range(paper, 0.9).high == pytest.approx(10.0 + 100.0)

    b = q_bounds(returns, lambda_e=0.1, lambda_a=0.05, u_e=2.0, u_a=4.0, entropy_coef=0.5, log_prob=-1.0)
    entropy = -0.99 * 100 * 0.5 * -1.0  # 49.5, on the high side
    lo0, hi0 = -200.0, 200.0 + entropy
    lo, hi = lo0 - 0.05 * 4.0 * 100, hi0 + 0.1 * 2.0 * 100  # -220, 269.5: both shapings under the cap
    assert (b.q_low, b.q_high) == pytest.approx((lo - (hi - lo), hi + (hi - lo)))
    assert (b.q_low, b.q_high) == pytest.approx((-709.5, 759.0))
    assert b.u_e_high == pytest.approx(((759.0 + 709.5) / 2) ** 2)  # member means all in [q_low, q_high]
    # Before any update: the scenario's range with one span of slack each side.
    assert dataclasses.astuple(q_bounds(returns, lambda_e=10.0)) == pytest.approx((-600.0, 600.0, 360_000.0))
    assert q_bounds(returns, lambda_e=10.0, u_e=0.1).q_high == pytest.approx(200 + 100 + 500)
    # The lambda_e bonus is worth at most the span of the returns (400): lambda_e = 10 and u_e = 1e10 allow
    # [-200, 600] and one span of 800 each side, not a mean Q of 1e13.
    capped = q_bounds(returns, lambda_e=10.0, u_e=1e10)
    assert dataclasses.astuple(capped) == pytest.approx((-1000.0, 1400.0, 1200.0**2))


def test_verdicts_name_what_left_the_bounds():
    b = QBounds(-600.0, 600.0, 360_000.0)
    assert b.verdict(599.0, 359_999.0) is None and b.verdict(None, None) is None
    assert b.verdict(601.0, 1.0) == "mean Q 601 outside [-600, 600]"
    assert b.verdict(-601.0, 1.0) == "mean Q -601 outside [-600, 600]"
    assert b.verdict(0.0, 1.6e10) == "u_e 1.6e+10 above 3.6e+05"
    assert return_range(None, 0.99) is None  # no scenario, no bound: never flagged


def tiny(scenario: str = "paper", **agent) -> TrainConfig:
    """test_agent_training's tiny run: 1000 steps, narrower networks, a record every 50 steps."""
    config = training_run(1000, hidden_sizes=(32, 32), batch_size=32, **agent)
    return dataclasses.replace(config, scenario=scenario, log_interval=50)


def test_a_normal_tiny_run_is_not_flagged(tmp_path):
    out = tmp_path / "normal"
    summary = Trainer(tiny(lambda_e=1e-2), out).run()
    records = read_jsonl(out / "metrics.jsonl")
    learning = [r for r in records if r["q_mean"] is not None]
    assert len(learning) >= 10
    assert all(r["q_low"] < r["q_mean"] < r["q_high"] and r["u_e"] < r["u_e_high"] for r in learning)
    assert not any(r["runaway"] for r in records)
    assert not (out / "runaway.json").exists() and summary["runaway_step"] is None
    assert "RUNAWAY" not in postfix(records[-1])


@pytest.fixture(scope="module")
def narrow(tmp_path_factory) -> Path:
    """The paper scenario with only the heading reward (no success bonus, no detection penalty): at gamma
    = 0.5 its returns lie in [0, 2], so the critics outgrow them within a few hundred steps. On the paper
    scenario the mean Q of these tiny networks climbs from 0 to ~100 in 1500 steps, short of q_high ~1.5e3:
    Adam bounds how fast the critics climb, whatever lambda_e."""
    text = (REPO / "scenarios" / "paper.toml").read_text()
    for old in ("\nsuccess_bonus = 100.0\n", "\ndetection_penalty = 200.0\n"):
        assert old in text
        text = text.replace(old, old.split("=")[0] + "= 0.0\n")
    path = tmp_path_factory.mktemp("scenario") / "narrow.toml"
    path.write_text(text)
    return path


RUNAWAY_AGENT = dict(
    gamma=0.5, lambda_e=1e6, lambda_e_schedule="constant", learning_starts=100, updates_per_step=0.5
)


def test_a_huge_exploration_weight_is_flagged_once_and_training_goes_on(tmp_path, narrow):
    out = tmp_path / "huge"
    said: list[str] = []
    summary = Trainer(tiny(str(narrow), **RUNAWAY_AGENT), out, say=said.append).run()
    records = read_jsonl(out / "metrics.jsonl")
    flagged = [r for r in records if r["runaway"]]
    assert flagged and records[-1]["step"] >= 1000  # flagged, not stopped
    first = flagged[0]
    learning = [r for r in records if r["u_e"] is not None]
    assert first["step"] <= 900  # within a few hundred steps of learning_starts = 100
    assert first["q_mean"] > first["q_high"] > 0 and first["u_e"] > 100 * learning[0]["u_e"]  # both ran away
    saved = json.loads((out / "runaway.json").read_text())
    assert {k: saved[k] for k in ("step", "q_mean", "q_low", "q_high", "lambda_e", "u_e")} == {
        k: first[k] for k in ("step", "q_mean", "q_low", "q_high", "lambda_e", "u_e")
    }
    assert saved["lambda_e"] == 1e6 and saved["stopped"] is False
    assert summary["runaway_step"] == first["step"]
    assert [line for line in said if line.startswith("runaway at step")] == [
        f"runaway at step {first['step']}: mean Q {first['q_mean']:.4g} outside [{first['q_low']:.4g}, "
        f"{first['q_high']:.4g}] (lambda_e = 1e+06); wrote {out / 'runaway.json'}"
    ]
    assert postfix(first).endswith(" RUNAWAY")


def test_stop_on_runaway_exits_3_keeps_the_last_checkpoint_and_stops_again_on_resume(
    tmp_path, narrow, capsys
):
    out = tmp_path / "stopped"
    argv = [
        "train", "--scenario", str(narrow), "--steps", "1000", "--num-envs", "4", "--hidden", "32", "32",
        "--ensemble", "3", "--batch-size", "32", "--learning-starts", "100", "--updates-per-step", "0.5",
        "--gamma", "0.5", "--lambda-e", "1e6", "--lambda-e-schedule", "constant", "--log-every", "50",
        "--checkpoint-every", "500", "--no-progress", "--stop-on-runaway", "--out", str(out),
    ]  # fmt: skip
    assert main(argv) == 3
    err = capsys.readouterr().err.strip().splitlines()
    saved = json.loads((out / "runaway.json").read_text())
    step = saved["step"]
    assert saved["stopped"] is True
    assert len(err) == 2 and err[0].startswith(f"runaway at step {step}: mean Q ")
    assert err[1].startswith(f"flightuq train: training ran away at step {step} (gradient step ")
    assert "outside [" in err[1] and "(lambda_e = 1e+06)" in err[1]
    # Nothing was saved after the flag: the newest checkpoint is the last good one, and it is named.
    (newest, ckpt, _), *_ = checkpoint_paths(out)
    assert newest < step and err[1].endswith(f"last good checkpoint: {ckpt}")
    assert saved["last_good_checkpoint"] == str(ckpt)
    assert not (out / "model.safetensors").exists()
    assert read_jsonl(out / "metrics.jsonl")[-1]["step"] == step

    # Resumed, the steps after the checkpoint are trained again and run away again at the same step.
    config = TrainConfig.from_dict(json.loads((out / "config.json").read_text()))
    with pytest.raises(TrainingRunaway, match=f"training ran away at step {step} "):
        Trainer(config, out, resume=True, say=lambda line: None).run()
    assert json.loads((out / "runaway.json").read_text())["step"] == step
