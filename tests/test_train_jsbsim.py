"""Training on a backend whose aircraft step in workers, on a stand-in for the JSBSim vector env
(`support.worker_stepped_env.WorkerSteppedEnv`: the kinematic env behind step_async/step_wait, no saveable
state): the overlapped order of data and updates, resume with episodes restarted, --backend and the worker
options, --init-from, the sweep's backend key, and the bad inputs that are one line and exit 2."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from support.worker_stepped_env import WorkerSteppedEnv

import flightuq.registration as registration
from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import checkpoint_paths, load_checkpoint
from flightuq.agent.config import BACKEND_IDS, AgentConfig, TrainConfig
from flightuq.agent.train import Trainer
from flightuq.agent.train_metrics import postfix
from flightuq.agent.trained import load_agent
from flightuq.cli import main
from flightuq.run_files import PARENT_FILE
from flightuq.study.data import RunData
from flightuq.study.grid import parse_plan

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
TINY = ["--hidden", "32", "32", "--ensemble", "3", "--batch-size", "32", "--no-progress"]


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory) -> Path:
    """The paper scenario with 40-decision episodes, so episodes end during a short run."""
    text = (REPO / "scenarios" / "paper.toml").read_text()
    path = tmp_path_factory.mktemp("scenario") / "short.toml"
    path.write_text(text.replace("\nmax_decisions = 800\n", "\nmax_decisions = 40\n"))
    return path


def tiny(scenario: Path, total: int = 1200, **kw) -> TrainConfig:
    train = dict(
        scenario=str(scenario),
        num_envs=4,
        total_steps=total,
        checkpoint_interval=400,
        log_interval=200,
        progress=False,
    )
    train.update({k: kw.pop(k) for k in list(kw) if k in TrainConfig.__dataclass_fields__})
    agent = dict(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=200)
    agent.update(kw)
    return TrainConfig(**train, agent=AgentConfig(**agent))


def record_updates(trainer: Trainer) -> list[tuple[int, int]]:
    """(buffer size, collector step) at every gradient step of `trainer`."""
    seen: list[tuple[int, int]] = []
    update = trainer.agent.update

    def recorded(*args, **kwargs):
        seen.append((len(trainer.buffer), trainer.collector.step))
        return update(*args, **kwargs)

    trainer.agent.update = recorded
    return seen


# --------------------------------------------------------------------------------------------------
# Overlap: the order of data and updates


def test_overlapped_updates_see_the_buffer_before_the_step_in_flight(tmp_path, short_scenario):
    """With overlap the gradient steps of step t run while t is in flight: the buffer they sample holds the
    transitions up to t - 1 (its size is the collector's count before t). Without, it holds t. The number
    of updates is the same; the weights differ (the data order changed)."""
    config = tiny(short_scenario, total=800)
    runs = {}
    for overlap in (True, False):
        trainer = Trainer(
            config, tmp_path / str(overlap), env=WorkerSteppedEnv(4, str(short_scenario)), overlap=overlap
        )
        seen = record_updates(trainer)
        trainer.run()
        runs[overlap] = (trainer, seen)
    on, off = runs[True][1], runs[False][1]
    assert len(on) == len(off) > 100
    # With overlap the collector has not counted step t either: its transitions are not in the buffer yet,
    # and the first update comes one step of 4 transitions earlier in the buffer's history.
    assert all(size == step for size, step in on) and all(size == step for size, step in off)
    assert off[0][0] - on[0][0] == 4
    a, b = (load_file(tmp_path / str(o) / "model.safetensors") for o in (True, False))
    assert int(a["updates"]) == int(b["updates"])
    assert not torch.equal(a["actor.head.weight"], b["actor.head.weight"])


def test_a_worker_stepped_env_overlaps_by_default_and_the_kinematic_env_does_not(tmp_path, short_scenario):
    config = tiny(short_scenario, total=100)
    assert Trainer(config, tmp_path / "a", env=WorkerSteppedEnv(4, str(short_scenario))).overlap
    assert not Trainer(config, tmp_path / "b").overlap


def test_the_same_seed_trains_the_same_overlapped_run(tmp_path, short_scenario):
    """The overlap changes the order, not its determinism: no timing enters the data (step time 2 ms)."""
    config = tiny(short_scenario, total=600)
    for name in ("a", "b"):
        Trainer(
            config, tmp_path / name, env=WorkerSteppedEnv(4, str(short_scenario), step_time_s=0.002)
        ).run()
    a, b = (load_file(tmp_path / name / "model.safetensors") for name in ("a", "b"))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


class FakeClock:
    """The trainer's clock, advanced only by the env's step and the gradient steps, by known durations."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class ClockedEnv(WorkerSteppedEnv):
    """The stand-in whose step takes `step_s` on the fake clock from step_async: step_wait moves the clock
    to the step's end if the learner has not passed it."""

    def __init__(self, num_envs: int, scenario: str, clock: FakeClock, step_s: float) -> None:
        super().__init__(num_envs, scenario)
        self.clock, self.step_s, self.ready = clock, step_s, 0.0

    def step_async(self, actions):
        super().step_async(actions)
        self.ready = self.clock.now + self.step_s

    def step_wait(self):
        self.clock.now = max(self.clock.now, self.ready)
        return super().step_wait()


def test_the_learner_wait_share_is_the_waited_time_over_the_interval_and_the_bar_shows_it(
    tmp_path, short_scenario
):
    """A worker step of 3 s and gradient steps of 0.25 s on a fake clock, 4 aircraft and 1 update per
    transition: a step that trains overlaps 4 x 0.25 = 1 s of updates with the 3 s step and waits 2 s; the
    reset step after each 40-decision episode (all 4 aircraft end together) stores nothing, trains nothing
    and waits 3 s. So each interval of 200 decisions is 50 steps with transitions and one reset step, 153 s;
    the first (steps 4..200) trains only at its last step (step 200 = learning_starts) and waits 153 - 1 s,
    the later ones wait 50 x 2 + 3 s. Rates: 200 decisions and the updates over 153 s."""
    clock = FakeClock()
    config = tiny(short_scenario, total=600, updates_per_step=1.0, learning_starts=200)
    trainer = Trainer(
        config, tmp_path / "r", env=ClockedEnv(4, str(short_scenario), clock, step_s=3.0), clock=clock
    )
    update = trainer.agent.update

    def timed_update(*args, **kwargs):
        clock.now += 0.25
        return update(*args, **kwargs)

    trainer.agent.update = timed_update
    trainer.run()
    records = read_jsonl(tmp_path / "r" / "metrics.jsonl")
    assert [r["step"] for r in records] == [200, 400, 600]
    wall = 51 * 3.0
    assert [r["learner_wait_share"] for r in records] == pytest.approx(
        [(wall - 1.0) / wall, (50 * 2.0 + 3.0) / wall, (50 * 2.0 + 3.0) / wall], rel=1e-12
    )
    assert [r["env_steps_per_s"] for r in records] == pytest.approx([200 / wall] * 3, rel=1e-12)
    assert [r["grad_steps_per_s"] for r in records] == pytest.approx([4 / wall, 200 / wall, 200 / wall])
    assert records[-1]["wall_s"] == pytest.approx(3 * wall)
    assert all(r["episodes_restarted"] == 0 for r in records)
    bar = postfix(records[-1])
    assert "dec/s" in bar and "wait 67%" in bar  # 103 / 153


# --------------------------------------------------------------------------------------------------
# Resume when the env's state cannot be saved


class Killed(Exception):
    pass


def test_a_killed_run_resumes_with_its_episodes_in_flight_restarted_and_counts_consistent(
    tmp_path, short_scenario
):
    """Stopped after its checkpoint at 700 (mid log interval), resumed on a fresh stand-in: one line says how
    many episodes in flight start again, every later metrics record counts them, steps continue from the
    checkpoint without a gap or a repeat, and every transition is in the buffer once."""
    # 40-decision episodes flown in step by all 4 aircraft: 160 transitions a cycle, so 700 is mid-episode.
    config = tiny(short_scenario, total=1400, buffer_capacity=100_000, checkpoint_interval=700)
    out = tmp_path / "run"

    def kill(record: dict) -> None:
        if record["step"] > 800:
            raise Killed

    with pytest.raises(Killed):
        Trainer(config, out, env=WorkerSteppedEnv(4, str(short_scenario))).run(on_log=kill)
    step, ckpt, _ = checkpoint_paths(out)[0]
    assert step == 700
    tensors, meta = load_checkpoint(ckpt)
    in_flight = int((~tensors["collector.autoreset"].numpy().astype(bool)).sum())
    assert in_flight >= 1 and "env" not in meta["collector"]  # no env state: get_state() is None

    said: list[str] = []
    resumed = Trainer(config, out, resume=True, env=WorkerSteppedEnv(4, str(short_scenario)), say=said.append)
    assert resumed.step == 700 and resumed.episodes == meta["episodes"]
    assert len(said) == 1 and f"the {in_flight} episodes in progress at step 700 start again" in said[0]
    resumed.run()

    records = read_jsonl(out / "metrics.jsonl")
    steps = [r["step"] for r in records]
    assert steps == sorted(set(steps)) and steps[-1] >= 1400
    assert {r["episodes_restarted"] for r in records if r["step"] <= 700} == {0}
    assert {r["episodes_restarted"] for r in records if r["step"] > 700} == {in_flight}
    episodes = [r["episodes"] for r in records]
    assert episodes == sorted(episodes) and episodes[-1] > meta["episodes"]
    _, final = load_checkpoint(out / "model.safetensors")
    assert final["episodes_restarted"] == in_flight and final["step"] == resumed.step
    assert len(ReplayBuffer.load(out / "buffer.npz")) == resumed.step  # each transition stored once


# --------------------------------------------------------------------------------------------------
# --backend and the worker options


@pytest.fixture
def fake_jsbsim(monkeypatch):
    """make_vector_env as the JSBSim vector env will take it, building the stand-in; records its kwargs."""
    calls: list[dict] = []
    real = registration.make_vector_env

    def make_vector_env(env_id, num_envs, scenario, **kwargs):
        if env_id != registration.JSBSIM_ID:
            assert not kwargs
            return real(env_id, num_envs, scenario)
        calls.append({"num_envs": num_envs, **kwargs})
        return WorkerSteppedEnv(num_envs, scenario)

    monkeypatch.setattr(registration, "make_vector_env", make_vector_env)
    return calls


def test_backend_ids_are_the_registrations():
    assert BACKEND_IDS == registration.BACKENDS


def test_train_backend_jsbsim_passes_the_workers_and_records_them(
    tmp_path, fake_jsbsim, short_scenario, capsys
):
    out = tmp_path / "j"
    argv = ["train", "--backend", "jsbsim", "--scenario", str(short_scenario), "--num-envs", "4",
            "--env-workers", "2", "--steps", "500", "--learning-starts", "200", "--checkpoint-every", "250",
            "--log-every", "250", *TINY, "--out", str(out)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    assert fake_jsbsim == [{"num_envs": 4, "workers": 2, "workers_on": "local", "address": None}]
    saved = json.loads((out / "config.json").read_text())
    assert (saved["backend"], saved["env_id"], saved["env_workers"]) == ("jsbsim", registration.JSBSIM_ID, 2)
    # W may change on resume (it changes no transition); the backend may not.
    assert main(["train", "--resume", str(out), "--steps", "750", "--env-workers", "1", "--no-progress"]) == 0
    assert fake_jsbsim[-1]["workers"] == 1
    assert "episodes in progress at step 500 start again" in capsys.readouterr().err
    assert main(["train", "--resume", str(out), "--steps", "1000", "--backend", "kinematic"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend is 'jsbsim' in this run and cannot change on resume" in err


def test_env_jsbsim_id_alone_picks_the_backend_and_workers_default_to_the_cores(
    tmp_path, fake_jsbsim, short_scenario
):
    config = dataclasses.replace(tiny(short_scenario, total=50), env_id=registration.JSBSIM_ID)
    trainer = Trainer(config, tmp_path / "r")
    assert trainer.config.backend == "jsbsim" and trainer.overlap
    assert 1 <= trainer.config.env_workers <= 4 and fake_jsbsim[0]["workers"] == trainer.config.env_workers


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--backend", "jsbsim", "--env", "CartPole-v1"], "--backend: conflicts with --env CartPole-v1"),
        (["--backend", "jsbsim", "--env", "flightuq/HeadingKinematic-v0"], "--backend: conflicts with --env"),
        (["--env-workers", "2"], "--env-workers: only with --backend jsbsim"),
        (["--env-workers-on", "ray"], "--env-workers-on: only with --backend jsbsim"),
        (
            ["--backend", "jsbsim", "--env-workers", "0"],
            "--env-workers: must be an integer from 1 to --num-envs",
        ),
        (["--backend", "jsbsim", "--num-envs", "2", "--env-workers", "3"], "--num-envs (2 aircraft"),
        (["--backend", "jsbsim", "--address", "10.0.0.1:6379"], "--address: only with --env-workers-on ray"),
        (["--init-buffer"], "--init-buffer: needs --init-from RUN"),
    ],
)
def test_bad_backend_options_are_one_line_exit_2_and_nothing_written(tmp_path, capsys, args, message):
    assert main(["train", *args, "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "r").exists()


def test_jsbsim_with_a_kinematic_only_scenario_option_is_refused(tmp_path, capsys, fake_jsbsim):
    text = (REPO / "scenarios" / "paper.toml").read_text()
    assert 'turn_model = "coordinated"' in text
    scenario = tmp_path / "uniform.toml"
    scenario.write_text(text.replace('turn_model = "coordinated"', 'turn_model = "uniform"'))
    argv = [
        "train",
        "--backend",
        "jsbsim",
        "--scenario",
        str(scenario),
        "--out",
        str(tmp_path / "r"),
        "--no-progress",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and 'kinematic.turn_model = "uniform"' in err
    assert not (tmp_path / "r").exists() and fake_jsbsim == []  # refused before any worker started


def test_an_unreachable_ray_address_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, monkeypatch):
    """The env layer raises ConfigError for a cluster it cannot reach; the trainer builds the env before it
    writes anything."""
    from flightuq.errors import ConfigError

    def unreachable(env_id, num_envs, scenario, **kwargs):
        raise ConfigError(f"--address {kwargs['address']}: no Ray cluster answers there")

    monkeypatch.setattr(registration, "make_vector_env", unreachable)
    argv = ["train", "--backend", "jsbsim", "--env-workers-on", "ray", "--address", "10.255.255.1:6379",
            "--out", str(tmp_path / "r"), "--no-progress"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--address 10.255.255.1:6379: no Ray cluster answers there" in err
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------------------------------
# --init-from


@pytest.fixture(scope="module")
def parent_run(tmp_path_factory, short_scenario) -> Path:
    out = tmp_path_factory.mktemp("parent") / "p"
    Trainer(tiny(short_scenario, total=600), out).run()
    return out


def test_init_from_starts_from_the_parents_weights_with_a_fresh_optimiser(
    tmp_path, parent_run, short_scenario
):
    parent = load_file(parent_run / "model.safetensors")
    config = dataclasses.replace(tiny(short_scenario, total=400), init_from=str(parent_run))
    child = Trainer(config, tmp_path / "child")
    state = child.agent.state_tensors()
    for k in parent:
        if k.split(".")[0] in ("actor", "critic", "target_critic") or k in ("log_entropy_coef", "mean_sigma"):
            assert torch.equal(state[k], parent[k]), k
    assert not any(k.startswith("optim.") for k in state) and child.agent.updates == 0
    assert len(child.buffer) == 0
    record = json.loads((tmp_path / "child" / PARENT_FILE).read_text())
    digest = hashlib.sha256((parent_run / "model.safetensors").read_bytes()).hexdigest()
    assert record["model_sha256"] == digest and record["optimiser"] == "fresh" and record["step"] == 600
    child.run()
    _, meta = load_checkpoint(tmp_path / "child" / "model.safetensors")
    assert meta["parent"] == record and meta["step"] == 400


def test_init_buffer_carries_the_parents_transitions_and_deployment_reads_the_childs(
    tmp_path, parent_run, short_scenario
):
    config = dataclasses.replace(
        tiny(short_scenario, total=400), init_from=str(parent_run), init_buffer=True, init_optimiser=True
    )
    child = Trainer(config, tmp_path / "child")
    parent_buffer = ReplayBuffer.load(parent_run / "buffer.npz")
    assert len(child.buffer) == len(parent_buffer) == 600
    assert any(k.startswith("optim.") for k in child.agent.state_tensors())
    child.run()
    agent = load_agent(tmp_path / "child")
    # The child's own buffer (parent's transitions, then its own) is what deployment normalises from.
    assert len(agent.buffer) == 1000
    np.testing.assert_array_equal(agent.buffer_observations()[:600], parent_buffer.stored("observations"))
    record = json.loads((tmp_path / "child" / PARENT_FILE).read_text())
    assert record["transitions_carried"] == 600 and record["optimiser"] == "carried"


def test_init_from_a_run_of_another_observation_size_is_one_line(tmp_path, parent_run, capsys):
    text = (REPO / "scenarios" / "paper.toml").read_text()
    scenario = tmp_path / "wind-obs.toml"
    scenario.write_text(text.replace("[observation]\n", "[observation]\nwind = true\n"))
    argv = [
        "train",
        "--scenario",
        str(scenario),
        "--init-from",
        str(parent_run),
        *TINY,
        "--out",
        str(tmp_path / "r"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--init-from {parent_run}: its policy observes" in err
    assert not (tmp_path / "r").exists()


def test_init_from_another_network_size_is_one_line(tmp_path, parent_run, short_scenario, capsys):
    argv = ["train", "--scenario", str(short_scenario), "--init-from", str(parent_run), "--hidden", "64", "64",
            "--ensemble", "3", "--no-progress", "--out", str(tmp_path / "r")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "(--ensemble, --hidden)" in err and not (tmp_path / "r").exists()


@pytest.mark.parametrize("what", ["missing", "corrupt", "empty"])
def test_init_from_a_missing_or_corrupt_run_is_one_line(tmp_path, capsys, what):
    run = tmp_path / "bad"
    if what != "missing":
        run.mkdir()
    if what == "corrupt":
        (run / "model.safetensors").write_bytes(b"not a checkpoint")
        (run / "buffer.npz").write_bytes(b"nor a buffer")
    assert main(["train", "--init-from", str(run), *TINY, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--init-from {run}" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------------------------------
# Sweeps and the study


def test_the_sweep_takes_the_backend_as_a_grid_key(tmp_path):
    data = {"train": {"total_steps": 1000}, "grid": {"backend": ["kinematic", "jsbsim"]}}
    runs = {r.name: r.config for r in parse_plan(data, tmp_path / "s.toml").runs}
    assert runs["backend=kinematic"].env_id == registration.KINEMATIC_ID
    assert runs["backend=jsbsim"].env_id == registration.JSBSIM_ID
    assert runs["backend=jsbsim"].backend == "jsbsim"
    plain = parse_plan({"train": {"total_steps": 1000}}, tmp_path / "s.toml").runs[0].config
    assert plain.backend == "kinematic"


def test_where_the_workers_run_is_not_part_of_the_design_and_the_backend_is():
    base = TrainConfig(backend="jsbsim", env_id=registration.JSBSIM_ID, env_workers=2).to_dict()
    other_w = {**base, "env_workers": 8, "env_workers_on": "ray"}
    kinematic = {**base, "backend": "kinematic", "env_id": registration.KINEMATIC_ID, "env_workers": None}
    design = [RunData(str(i), c, []).design() for i, c in enumerate((base, other_w, kinematic))]
    assert design[0] == design[1] != design[2]
    # A run folder from before --backend reads as the kinematic backend's.
    old = {k: v for k, v in kinematic.items() if k not in ("backend", "init_from", "init_buffer")}
    assert RunData("old", old, []).design() == design[2]


# --------------------------------------------------------------------------------------------------
# The real JSBSim vector env


def test_train_on_the_jsbsim_vector_env_with_two_workers_and_resume(tmp_path, short_scenario, capsys):
    """`flightuq train --backend jsbsim --env-workers 2` end to end (~10 s): the run overlaps, records the
    backend and W, and a resume (with W = 1) restarts the episodes in flight and continues the count."""
    out = tmp_path / "j"
    argv = ["train", "--backend", "jsbsim", "--scenario", str(short_scenario), "--num-envs", "4",
            "--env-workers", "2", "--steps", "240", "--learning-starts", "80", "--checkpoint-every", "120",
            "--log-every", "120", *TINY, "--out", str(out)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    saved = json.loads((out / "config.json").read_text())
    assert (saved["backend"], saved["env_workers"]) == ("jsbsim", 2)
    assert main(["train", "--resume", str(out), "--steps", "360", "--env-workers", "1", "--no-progress"]) == 0
    assert "episodes in progress at step 240 start again" in capsys.readouterr().err
    records = read_jsonl(out / "metrics.jsonl")
    assert [r["step"] for r in records] == [120, 240, 360]
    assert [r["episodes_restarted"] for r in records] == [0, 0, 4]
    assert all(r["updates"] > 0 and 0.0 < r["learner_wait_share"] <= 1.0 for r in records)
    assert len(ReplayBuffer.load(out / "buffer.npz")) == 360
