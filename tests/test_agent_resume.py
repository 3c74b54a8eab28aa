"""Resume is exact: a loaded checkpoint continues like the agent that wrote it, an interrupted run like the
uninterrupted one; and resuming copes with what goes wrong (unreadable newest checkpoint, another buffer
size, a generator state from another device, a changed algorithm setting)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import checkpoint_paths, load_checkpoint, save_checkpoint
from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.sac import Batch, EnsembleSAC, noise_seed
from flightuq.agent.train import Trainer
from flightuq.agent.train_signals import NOTES
from flightuq.cli import main
from flightuq.errors import ConfigError

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
TIMING = {"wall_s", "env_steps_per_s", "grad_steps_per_s", "train_wall_s", "learner_wait_share"}


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def agent_config(**kw) -> AgentConfig:
    return AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, **kw)


def batches(n: int, obs_dim: int = 4) -> list[Batch]:
    rng = np.random.default_rng(0)
    return [
        Batch.from_numpy(
            (
                rng.normal(size=(32, obs_dim)).astype(np.float32),
                rng.uniform(-1, 1, (32, 1)).astype(np.float32),
                rng.normal(size=32).astype(np.float32),
                rng.normal(size=(32, obs_dim)).astype(np.float32),
                (rng.random(32) < 0.2).astype(np.float32),
            ),
            torch.device("cpu"),
        )
        for _ in range(n)
    ]


def test_a_loaded_agent_continues_exactly_like_the_one_that_wrote_it():
    """k updates, save; m more on the writer; a fresh agent (other seed) loads and runs the same m:
    identical statistics and identical state (parameters, targets, optimiser, alpha, mean_sigma,
    generator)."""
    k, m = 4, 5
    data = batches(k + m)
    writer = EnsembleSAC(4, 1, agent_config(seed=1))
    for batch in data[:k]:
        writer.update(batch, 1e-2, 1e-2)
    saved = writer.state_tensors()
    expected = [writer.update(batch, 1e-2, 1e-2) for batch in data[k:]]

    reader = EnsembleSAC(4, 1, agent_config(seed=2))
    assert reader.load_state_tensors(saved) is None
    assert [reader.update(batch, 1e-2, 1e-2) for batch in data[k:]] == expected
    final_w, final_r = writer.state_tensors(), reader.state_tensors()
    assert final_w.keys() == final_r.keys()
    for name, t in final_w.items():
        assert torch.equal(t, final_r[name]), name


def tiny_run(scenario: Path, total: int, **kw) -> TrainConfig:
    return TrainConfig(
        scenario=str(scenario),
        num_envs=4,
        total_steps=total,
        checkpoint_interval=kw.pop("checkpoint_interval", 700),
        log_interval=250,
        eval_interval=kw.pop("eval_interval", 0),
        eval_episodes=4,
        progress=False,
        agent=AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=300, **kw),
    )


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory) -> Path:
    """The paper scenario with 40-decision episodes, so that episodes end (truncated) during a short run."""
    text = (REPO / "scenarios" / "paper.toml").read_text()
    assert "\nmax_decisions = 800\n" in text
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text(text.replace("\nmax_decisions = 800\n", "\nmax_decisions = 40\n"))
    return path


class Interrupted(Exception):
    pass


@pytest.fixture
def python_signal_handlers():
    """Python's own SIGINT and SIGTERM handling for the test, whatever the process was started with (a
    shell's background job, `nohup`, ignores SIGINT, and the trainer rightly leaves an ignored signal
    ignored); the process's handlers are put back after."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for signum, handler in saved.items():
        signal.signal(signum, signal.SIG_DFL if handler is None else handler)


@pytest.mark.parametrize("how", ["killed", "ctrl-c", "sigterm"])
@pytest.mark.usefixtures("python_signal_handlers")
def test_an_interrupted_run_resumes_exactly_like_the_uninterrupted_one(tmp_path, short_scenario, how):
    """Kinematic vector env, 4 aircraft: interrupted mid log interval, mid episodes, resumed, it writes the
    same metrics and evaluations and ends with the same weights, optimiser, generators, collector state and
    buffer as the run that was never interrupted. Killed: it resumes from its checkpoint at 1400 steps;
    Ctrl-C (SIGINT) or SIGTERM at the log record after 1500: it writes a checkpoint at that step first and
    resumes from there."""
    signum = {"ctrl-c": signal.SIGINT, "sigterm": signal.SIGTERM}.get(how)
    config = tiny_run(short_scenario, 1800, eval_interval=900, lambda_e=1e-2, lambda_e_schedule="linear")
    Trainer(config, tmp_path / "straight").run()
    said: list[str] = []
    at: list[int] = []

    def interrupt(record: dict) -> None:
        if record["step"] > 1500 and not at:
            at.append(record["step"])
            if signum is None:
                raise Interrupted
            os.kill(os.getpid(), signum)

    with pytest.raises(Interrupted if signum is None else KeyboardInterrupt) as stopped:
        Trainer(config, tmp_path / "cut", say=said.append).run(on_log=interrupt)
    expected = 1400 if signum is None else at[0]
    assert checkpoint_paths(tmp_path / "cut")[0][0] == expected
    assert signum is None or expected % 700 != 0  # the interrupt's own checkpoint, off the periodic ones
    assert said == ([] if signum is None else [NOTES[signum]])
    assert signum is None or stopped.value.signum == signum
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the trainer's handlers are gone
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    said: list[str] = []
    resumed = Trainer(config, tmp_path / "cut", resume=True, say=said.append)
    assert resumed.step == expected and said == []
    resumed.run()

    for name in ("metrics.jsonl", "evals.jsonl"):
        straight, cut = (read_jsonl(tmp_path / run / name) for run in ("straight", "cut"))
        assert len(straight) == len(cut) > 1
        for a, b in zip(straight, cut, strict=True):
            assert {k: v for k, v in a.items() if k not in TIMING} == {
                k: v for k, v in b.items() if k not in TIMING
            }
    records = read_jsonl(tmp_path / "cut" / "metrics.jsonl")
    assert records[-1]["episodes"] > 30 and records[-1]["return_mean"] is not None
    a, b = (load_file(tmp_path / run / "model.safetensors") for run in ("straight", "cut"))
    assert a.keys() == b.keys() and any(k.startswith("collector.env.") for k in a)
    for name in a:
        assert torch.equal(a[name], b[name]), name
    buf_a, buf_b = (ReplayBuffer.load(tmp_path / run / "buffer.npz") for run in ("straight", "cut"))
    for field in ("observations", "actions", "rewards", "next_observations", "terminated"):
        np.testing.assert_array_equal(buf_a.stored(field), buf_b.stored(field))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, short_scenario) -> Path:
    out = tmp_path_factory.mktemp("runs") / "finished"
    Trainer(tiny_run(short_scenario, 1000, checkpoint_interval=500), out).run()
    return out


@pytest.fixture
def run_copy(finished_run, tmp_path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(finished_run, out)
    return out


def resume(run: Path, **changes) -> tuple[Trainer, list[str]]:
    config = TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
    agent = {k: v for k, v in changes.items() if hasattr(config.agent, k)}
    train = {k: v for k, v in changes.items() if k not in agent}
    config = dataclasses.replace(config, **train, agent=dataclasses.replace(config.agent, **agent))
    said: list[str] = []
    return Trainer(config, run, resume=True, say=said.append), said


@pytest.mark.parametrize("broken", ["checkpoint", "buffer"])
def test_resume_skips_an_unreadable_newest_checkpoint_and_says_so(run_copy, broken):
    (newest, ckpt, buf), (older, _, _) = checkpoint_paths(run_copy)
    path = ckpt if broken == "checkpoint" else buf
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # a write cut short
    trainer, said = resume(run_copy, total_steps=600)
    assert trainer.step == older < newest
    assert len(said) == 1 and said[0].startswith(f"skipped checkpoint {ckpt.name}: {path}: not a readable")
    trainer.run()
    assert load_checkpoint(run_copy / "model.safetensors")[1]["step"] == trainer.step >= 600


def test_resume_with_every_checkpoint_unreadable_is_one_error(run_copy):
    for _, ckpt, _ in checkpoint_paths(run_copy):
        ckpt.write_bytes(b"\0" * 10)
    with pytest.raises(ConfigError, match=r"^--resume .*: no usable checkpoint in .*checkpoints \(none of "):
        resume(run_copy)


def test_train_resume_command_reports_the_skipped_checkpoint(run_copy, capsys):
    _, ckpt, _ = checkpoint_paths(run_copy)[0]
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    assert main(["train", "--resume", str(run_copy), "--steps", "1100"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"skipped checkpoint {ckpt.name}: ") and "step_0000000500" in err[1]


def test_buffer_reloaded_with_another_capacity_keeps_first_in_first_out(tmp_path):
    """Capacity 4, transitions 0..5 (a wrapped ring), reloaded at capacity 6, then 6, 7, 8: the ring holds
    the newest six, 3..8, and the next add overwrites the oldest, 3. Reloaded at 3: the newest three."""
    buf = ReplayBuffer(4, 1, 1)

    def add(buffer: ReplayBuffer, values) -> None:
        for v in values:
            x = np.full((1, 1), v, np.float32)
            buffer.add(x, x, np.array([v], np.float32), x, np.zeros(1))

    add(buf, range(6))
    assert buf.chronological("rewards").tolist() == [2, 3, 4, 5]
    path = tmp_path / "b.npz"
    buf.save(path)
    bigger = ReplayBuffer.load(path, capacity=6)
    add(bigger, [6, 7, 8])
    assert bigger.chronological("rewards").tolist() == [3, 4, 5, 6, 7, 8]
    add(bigger, [9])
    assert bigger.chronological("rewards").tolist() == [4, 5, 6, 7, 8, 9]
    smaller = ReplayBuffer.load(path, capacity=3)
    assert smaller.chronological("rewards").tolist() == [3, 4, 5] and len(smaller) == 3
    add(smaller, [6])
    assert smaller.chronological("rewards").tolist() == [4, 5, 6]
    np.testing.assert_array_equal(smaller.chronological("observations")[:, 0], [4, 5, 6])
    same = ReplayBuffer.load(path)
    assert same.position == buf.position and same.chronological("rewards").tolist() == [2, 3, 4, 5]


def test_resume_with_another_buffer_capacity_says_so(run_copy):
    trainer, said = resume(run_copy, buffer_capacity=600)
    assert trainer.buffer.capacity == 600 and len(trainer.buffer) == 600
    assert said == [
        "resume: replay buffer capacity 1000000 -> 600, holding its newest 600 transitions oldest first"
    ]


def fake_device_generator(path: Path) -> None:
    """Rewrite a checkpoint as if its noise generator had been a CUDA one (16 bytes of state)."""
    tensors, meta = load_checkpoint(path)
    assert tensors["noise_rng"].numel() == 5056  # a CPU generator's
    tensors["noise_rng"] = torch.arange(16, dtype=torch.uint8)
    save_checkpoint(path, tensors, meta)


def test_resume_with_a_generator_state_from_another_device_reseeds_and_says_so(run_copy):
    _, ckpt, _ = checkpoint_paths(run_copy)[0]
    fake_device_generator(ckpt)
    trainer, said = resume(run_copy, total_steps=1100)
    updates = trainer.agent.updates
    assert said == [
        f"resume: noise generator state of 16 bytes was written on another kind of device than cpu; "
        f"re-seeded it from seed 0 and update {updates}"
    ]
    reseeded = torch.Generator().manual_seed(noise_seed(0, updates)).get_state()
    assert torch.equal(trainer.agent.noise.get_state(), reseeded)
    trainer.run()


def test_resume_refuses_a_changed_algorithm_setting(run_copy, capsys):
    assert main(["train", "--resume", str(run_copy), "--ensemble", "4"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert (
        "--ensemble is 3 in this run and cannot change on resume (got 4); a resume may change --steps" in err
    )
    with pytest.raises(ConfigError, match=r"--gamma is 0\.99 in this run and cannot change on resume"):
        resume(run_copy, gamma=0.9)
