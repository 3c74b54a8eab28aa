"""Training runs end to end on tiny configs: run folder, checkpoints, resume after SIGKILL, divergence guard,
`flightuq train/evaluate` and their argument errors, and SB3 on our env (exact resume: test_agent_resume;
the deployment API: test_agent_deploy)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import checkpoint_paths, load_checkpoint
from flightuq.agent.config import AgentConfig, TrainConfig, auto_matmul_precision
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.train import Trainer, TrainingDiverged
from flightuq.cli import main

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
TINY = ["--hidden", "64", "64", "--ensemble", "3", "--batch-size", "64", "--no-progress"]


def tiny(total: int = 1500, **agent_kw) -> TrainConfig:
    agent = dict(
        ensemble_size=3, hidden_sizes=(64, 64), batch_size=64, learning_starts=300, updates_per_step=0.25
    )
    agent.update(agent_kw)
    return TrainConfig(
        num_envs=4,
        total_steps=total,
        checkpoint_interval=500,
        log_interval=250,
        progress=False,
        agent=AgentConfig(**agent),
    )


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    Trainer(tiny(lambda_e=1e-2, lambda_e_schedule="linear", lambda_e_decay_steps=1000), out).run()
    return out


def test_run_folder_holds_config_metrics_checkpoints_model_and_buffer(trained_run):
    cfg = json.loads((trained_run / "config.json").read_text())
    assert cfg["agent"]["ensemble_size"] == 3
    # The default "auto" precision is recorded as what it resolved to, so a resume keeps it.
    assert cfg["agent"]["matmul_precision"] == auto_matmul_precision("cpu")
    assert json.loads((trained_run / "scenario.json").read_text())["name"] == "paper"
    records = read_jsonl(trained_run / "metrics.jsonl")
    steps = [r["step"] for r in records]
    assert steps == sorted(steps) and steps[-1] >= 1500
    learning = [r for r in records if r["updates"] > 0 and r["u_e"] is not None]
    assert len(learning) >= 4
    for key in ("u_e", "u_a", "critic_loss", "actor_loss", "entropy_coef", "grad_steps_per_s"):
        assert all(np.isfinite(r[key]) for r in learning), key
    # The logged lambda_e is the linear schedule at the logged step.
    for r in records:
        assert r["lambda_e"] == pytest.approx(1e-2 * max(0.0, 1.0 - r["step"] / 1000))
    assert [s for s, _, _ in checkpoint_paths(trained_run)] == [1500, 1000]  # keep_checkpoints = 2
    assert (trained_run / "model.safetensors").is_file() and (trained_run / "buffer.npz").is_file()


@pytest.mark.parametrize(
    ("amx", "device", "expected"),
    [(True, "cpu", "bfloat16"), (False, "cpu", "float32"), (True, "cuda", "float32")],
)
def test_auto_matmul_precision_is_bfloat16_only_on_cpus_with_amx(monkeypatch, amx, device, expected):
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)
    assert AgentConfig(device=device).resolved().matmul_precision == expected
    assert AgentConfig(device=device, matmul_precision="float32").resolved().matmul_precision == "float32"
    monkeypatch.delattr(torch.cpu, "_is_amx_tile_supported")  # a torch without the probe: float32
    assert AgentConfig().resolved().matmul_precision == "float32"


def test_trainer_passes_the_scheduled_lambdas_to_every_update(tmp_path, monkeypatch):
    """Every update gets lambda_e(t) at the step t it is made at, and each metrics record's lambda_e is the
    one the updates at its step were given."""
    seen = []
    orig = EnsembleSAC.update

    def spy(self, batch, lambda_e, lambda_a):
        seen.append((trainer.step, lambda_e, lambda_a))
        return orig(self, batch, lambda_e, lambda_a)

    monkeypatch.setattr(EnsembleSAC, "update", spy)
    trainer = Trainer(
        tiny(
            800,
            lambda_e=1e-3,
            lambda_e_schedule="step",
            lambda_e_decay_steps=500,
            lambda_e_step_factor=0.5,
            lambda_a=0.2,
        ),
        tmp_path / "r",
    )
    trainer.run()
    assert len(seen) >= 100
    for step, lam_e, lam_a in seen:
        assert lam_e == pytest.approx(1e-3 * 0.5 ** (step // 500)) and lam_a == 0.2
    applied = {step: lam_e for step, lam_e, _ in seen}
    records = read_jsonl(tmp_path / "r" / "metrics.jsonl")
    logged = [r for r in records if r["step"] in applied]
    assert len(logged) >= 2 and any(r["step"] == 500 for r in logged)  # one on the schedule's step
    for r in logged:
        assert r["lambda_e"] == applied[r["step"]]


def test_buffer_ring_and_save_load(tmp_path):
    buf = ReplayBuffer(5, 2, 1)
    for k in range(3):
        n = 3
        obs = np.full((n, 2), k, np.float32) + np.arange(n)[:, None] / 10
        buf.add(
            obs, np.zeros((n, 1), np.float32), np.arange(n, dtype=np.float32) + 10 * k, obs + 1, np.zeros(n)
        )
    assert len(buf) == 5 and buf.position == 9 % 5
    # The 5 newest rewards: 20, 21, 22 overwrote slots 1..3 after 10, 11, 12 filled 3, 4, 0.
    assert sorted(buf.rewards.tolist()) == [11.0, 12.0, 20.0, 21.0, 22.0]
    buf.save(tmp_path / "b.npz")
    back = ReplayBuffer.load(tmp_path / "b.npz")
    np.testing.assert_array_equal(back.stored("rewards"), buf.stored("rewards"))
    assert back.position == buf.position and back.size == 5
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_resume_after_sigkill_continues(tmp_path):
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "flightuq.cli",
        "train",
        "--steps",
        "5000",
        "--num-envs",
        "4",
        *TINY,
        "--learning-starts",
        "300",
        "--checkpoint-every",
        "500",
        "--log-every",
        "250",
        "--out",
        str(out),
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and len(checkpoint_paths(out)) < 1:
        time.sleep(0.05)
    time.sleep(0.3)  # land the kill anywhere, possibly inside a checkpoint write
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    found = checkpoint_paths(out)
    assert found, "no checkpoint before the kill"
    killed_at = found[0][0]
    assert killed_at < 5000
    done = subprocess.run(
        [*cmd[:4], "--resume", str(out), "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert f"step {killed_at}" in done.stderr
    steps = [r["step"] for r in read_jsonl(out / "metrics.jsonl")]
    assert steps == sorted(set(steps)) and steps[-1] >= 5000
    _, meta = load_checkpoint(out / "model.safetensors")
    assert meta["step"] >= 5000 and meta["episodes"] >= 1


class NaNRewardAfter(gym.vector.VectorWrapper):
    """Injects a NaN reward once `after` env steps have been taken."""

    def __init__(self, env, after: int):
        super().__init__(env)
        self.after, self.taken = after, 0

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        self.taken += self.num_envs
        if self.taken > self.after:
            rew = rew.copy()
            rew[0] = np.nan
        return obs, rew, term, trunc, info


def test_divergence_guard_stops_with_what_and_when_and_keeps_the_last_checkpoint(tmp_path):
    from flightuq.agent.spaces import make_vector_env

    out = tmp_path / "nan"
    env = NaNRewardAfter(make_vector_env("flightuq/HeadingKinematic-v0", 4, "paper"), after=1100)
    trainer = Trainer(tiny(3000), out, env=env)
    with pytest.raises(TrainingDiverged, match=r"diverged at step 11\d\d .*critic_loss = nan") as err:
        trainer.run()
    assert "step_0000001000.safetensors" in str(err.value)
    record = json.loads((out / "diverged.json").read_text())
    assert 1100 < record["step"] < 1300 and "critic_loss" in record["what"]
    tensors, meta = load_checkpoint(record["last_good_checkpoint"])
    assert meta["step"] == 1000 and all(
        torch.isfinite(t).all() for t in tensors.values() if t.is_floating_point()
    )
    assert not (out / "model.safetensors").exists()


def test_train_command_reports_divergence_with_exit_3(tmp_path, capsys):
    """An absurd exploration weight (the paper saw lambda_e = 1 diverge) blows the targets up."""
    out = tmp_path / "blowup"
    argv = [
        "train",
        "--steps",
        "3000",
        "--num-envs",
        "4",
        *TINY,
        "--learning-starts",
        "300",
        "--out",
        str(out),
        "--lambda-e",
        "1e30",
        "--lambda-e-schedule",
        "constant",
        "--checkpoint-every",
        "400",
    ]
    assert main(argv) == 3
    err = capsys.readouterr().err.strip()
    assert err.startswith("flightuq train: training diverged at step ") and "last good checkpoint:" in err
    assert "\n" not in err and "Traceback" not in err
    assert json.loads((out / "diverged.json").read_text())["step"] < 3000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--steps", "-5"], "--steps: must be a positive integer (got -5)"),
        (["--ensemble", "1"], "--ensemble: must be an integer >= 2 (got 1)"),
        (["--cvar-alpha", "0"], "--cvar-alpha: must be in (0, 1] (got 0.0)"),
        (["--cvar-alpha", "1.5"], "--cvar-alpha: must be in (0, 1] (got 1.5)"),
        (["--scenario", "nowhere"], "nowhere: unknown scenario"),
        (
            ["--matmul-precision", "fp8"],
            "--matmul-precision: must be one of auto, float32, bfloat16 (got 'fp8')",
        ),
        (
            ["--lambda-e-schedule", "cosine"],
            "--lambda-e-schedule: must be one of constant, linear, exp, step",
        ),
    ],
)
def test_bad_train_arguments_give_one_line_and_exit_2(tmp_path, capsys, args, message):
    assert main(["train", *args, "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_train_and_evaluate_commands(tmp_path, capsys):
    out = tmp_path / "cli"
    assert (
        main(
            [
                "train",
                "--steps",
                "600",
                "--num-envs",
                "4",
                *TINY,
                "--learning-starts",
                "300",
                "--out",
                str(out),
                "--lambda-e",
                "1e-3",
                "--lambda-e-schedule",
                "exp",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "5", "--output", str(tmp_path / "e.json")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "e.json").read_text())
    assert printed["episodes"] == 5 and printed["step"] >= 600
    rates = (
        printed["success_rate"]
        + printed["detection_rate"]
        + printed["truncation_rate"]
        + printed["failure_rate"]
    )
    assert rates == pytest.approx(1.0)
    assert printed["mean_closest_approach_m"] > 0 and printed["mean_u_e"] >= 0
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "no such run folder" in capsys.readouterr().err


def test_evaluate_on_the_jsbsim_backend(trained_run, tmp_path, capsys):
    """A start 0.1 deg from the goal keeps the JSBSim flight short."""
    text = (REPO / "scenarios" / "paper.toml").read_text()
    assert "\nlon_deg = 3.0\n" in text
    near = tmp_path / "near.toml"
    near.write_text(text.replace("\nlon_deg = 3.0\n", "\nlon_deg = 0.1\n"))
    assert (
        main(
            ["evaluate", str(trained_run), "--episodes", "1", "--backend", "jsbsim", "--scenario", str(near)]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["env"] == "flightuq/HeadingJSBSim-v0" and result["episodes"] == 1
    assert result["success_rate"] + result["detection_rate"] + result["truncation_rate"] + result[
        "failure_rate"
    ] == pytest.approx(1.0)
    # The closest approach counts the start, 1.4 deg of the equator (155.9 km) from the detector.
    assert result["mean_decisions"] >= 1 and 0 < result["mean_closest_approach_m"] <= 155_900


def test_sb3_sac_runs_on_the_kinematic_env_unchanged():
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import Logger

    import flightuq  # noqa: F401

    env = gym.make("flightuq/HeadingKinematic-v0", scenario="paper")
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=100,
        batch_size=64,
        policy_kwargs={"net_arch": [64, 64]},
        seed=0,
        device="cpu",
    )
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in /tmp per learn()
    model.learn(total_timesteps=300)
    assert model.num_timesteps == 300
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)
