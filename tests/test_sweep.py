"""`flightuq sweep`: config errors, the local pool and Ray on a 2x2 grid of tiny runs (finished runs skipped,
an interrupted one resumed, a failing one reported while the others go on), and Ray's results arriving in
the driver's folder from workers that train in their own folders."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from flightuq.agent.checkpoint import load_checkpoint
from flightuq.cli import main
from flightuq.errors import ConfigError
from flightuq.run_files import read_lines
from flightuq.study.bundle import install, pack
from flightuq.study.grid import RunSpec, load_plan
from flightuq.study.remote import train_task
from flightuq.study.runs import execute, state
from flightuq.workflows.sweep import SweepOptions, sweep

torch.set_num_threads(1)

TINY = """
[train]
total_steps = 400
num_envs = 4
log_interval = 100
checkpoint_interval = 200
ensemble_size = 2
hidden_sizes = [16, 16]
batch_size = 32
learning_starts = 100
field_steps = [200, 400]
[grid]
lambda_e = [0.0, 0.01]
seed = [0, 1]
"""
KEYS = [
    "main/lambda_e=0,seed=0",
    "main/lambda_e=0,seed=1",
    "main/lambda_e=0.01,seed=0",
    "main/lambda_e=0.01,seed=1",
]
FINISHED, INTERRUPTED, FRESH, BROKEN = KEYS


def write_config(folder: Path, text: str = TINY) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "sweep.toml"
    path.write_text(text)
    return path


def specs(config: Path) -> dict[str, RunSpec]:
    return {r.key: r for r in load_plan(config).runs}


def interrupt(spec: RunSpec, folder: Path, steps: int = 200, **agent: object) -> None:
    """Train `steps` of `spec` in `folder`, then leave it as a SIGKILL after the checkpoint would."""
    import dataclasses

    cfg = dataclasses.replace(
        spec.config,
        total_steps=steps,
        field_steps=tuple(s for s in spec.config.field_steps if s <= steps),
        agent=dataclasses.replace(spec.config.agent, **agent),
    )
    execute(RunSpec(spec.group, spec.name, cfg), folder)
    for name in ("model.safetensors", "buffer.npz"):
        (folder / name).unlink()
    assert state(folder, spec) == "partial"


def prepare(sweep_dir: Path, config: Path, finished_from: Path | None = None) -> dict[str, RunSpec]:
    """One run finished (trained here, or copied from `finished_from`), one interrupted at 200 of 400 steps,
    one fresh (and, in `local_sweep`, one whose only checkpoint is unreadable)."""
    plan = specs(config)
    runs = sweep_dir / "runs"
    if finished_from is None:
        execute(plan[FINISHED], runs / FINISHED)
    else:
        shutil.copytree(finished_from, runs / FINISHED)
    interrupt(plan[INTERRUPTED], runs / INTERRUPTED)
    return plan


def gone(folder: Path, timeout_s: float = 30.0) -> bool:
    """Whether `folder` is removed within `timeout_s` (a Ray task cleans up after its last message)."""
    deadline = time.monotonic() + timeout_s
    while folder.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    return not folder.exists()


def model_tensors(folder: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(folder / "model.safetensors")[0]


# ----------------------------------------------------------------------------------------------------------
# Config errors


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[train]\nlamda_e = 0.1\n", "train.lamda_e: unknown key (did you mean lambda_e?)"),
        ("[grid]\nlambda_e = 0.1\n", "grid.lambda_e: must be a non-empty list of values"),
        ("[train]\ntotal_steps = 'many'\n", "train.total_steps: must be an integer (got 'many')"),
        ("[trian]\n", "trian: unknown key; allowed: sweep, train, grid, group, study"),
        ("[grid]\nlambda_e = [-1.0]\n", "grid.lambda_e: must be >= 0 (got -1.0"),
        ("[train]\ntotal_steps = -5\n", "train.total_steps: must be a positive integer (got -5"),
        ("", "[train], [grid] or [[group]]: none given"),
        ("[sweep]\nname = 'x'\n[train]\n", "[train], [grid] or [[group]]: none given"),
        ("[grid]\nscenario = ['nowhere']\n", "scenario: nowhere: unknown scenario"),
        ("[[group]]\nname = 'a'\n[[group]]\nname = 'a'\n", "group[1].name: 'a' is used by two groups"),
        (
            "[[group]]\nname = 'x'\ngrid = { seeds = [1] }\n",
            "group[0].grid.seeds: unknown key (did you mean seed?)",
        ),
    ],
)
def test_a_bad_config_is_one_line_naming_the_file_and_key_and_exit_2(tmp_path, capsys, text, message):
    config = write_config(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_plan(config)
    assert message in str(err.value) and str(config) in str(err.value)
    out = tmp_path / "out"
    assert main(["sweep", str(config), "--out", str(out), "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not out.exists()  # nothing written


def test_an_edited_config_is_refused_before_anything_in_the_folder_changes(tmp_path):
    """ensemble_size 3 -> 2 after the runs exist: one line naming the file, the run and the key, and the
    folder as it was (plan.json still describes the runs in it; nothing trained, skipped or rewritten)."""
    config = write_config(tmp_path, TINY.replace("lambda_e = [0.0, 0.01]", "lambda_e = [0.0]"))
    plan = specs(config)
    out = tmp_path / "sweep"
    for key, ensemble in (("main/lambda_e=0,seed=0", 3), ("main/lambda_e=0,seed=1", 2)):
        folder = out / "runs" / key
        folder.mkdir(parents=True)
        saved = plan[key].config
        saved = dataclasses.replace(saved, agent=dataclasses.replace(saved.agent, ensemble_size=ensemble))
        (folder / "config.json").write_text(json.dumps(saved.to_dict()))
        (folder / "model.safetensors").write_bytes(b"stands for a finished model")
        (folder / "metrics.jsonl").write_text(json.dumps({"step": 400}) + "\n")
        (folder / "sweep-run.json").write_text(
            json.dumps({"status": "finished", "step": 400, "wall_s": 12.5})
        )
    for name in ("plan.json", "summary.json", "sweep.toml"):
        (out / name).write_text(f"as the earlier invocation wrote {name}")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ConfigError) as e:
        sweep(SweepOptions(config, out, workers=1, progress=False), say=lambda _: None)
    assert str(e.value) == (
        f"{config}: changed since the runs in {out} trained: main/lambda_e=0,seed=0: ensemble_size (--ensemble) "
        "is 3 in the run, 2 in the config; give a new --out, or delete the runs it no longer describes to "
        "train them again"
    )
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_keys_map_to_config_fields_and_the_grid_is_their_product(tmp_path):
    plan = specs(write_config(tmp_path))
    assert list(plan) == KEYS
    run = plan["main/lambda_e=0.01,seed=1"]
    assert run.config.agent.lambda_e == 0.01 and run.config.agent.seed == 1
    assert run.config.total_steps == 400 and run.config.agent.hidden_sizes == (16, 16)
    assert run.config.progress is False  # the sweep draws the one progress bar
    assert run.config.field_steps == (200, 400) and run.config.stop_on_runaway is False


def test_missing_ray_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ConfigError, match=r"pip install flightuq\[ray\]"):
        sweep(SweepOptions(write_config(tmp_path), tmp_path / "out", runs_on="ray", progress=False))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs-on", "cloud"], "--runs-on invalid choice: 'cloud' (choose from 'local', 'ray')"),
        (["--address", "10.0.0.1:6379"], "--address: only with --runs-on ray"),
        (
            ["--runs-on", "ray", "--address", "127.0.0.1:1"],
            "address '127.0.0.1:1': cannot reach a Ray cluster",
        ),
        (["--backend", "ray"], "--backend ray: renamed; use --runs-on ray"),
        (["--backend", "jsbsim"], "--backend jsbsim: not an option here; --runs-on local|ray says where"),
    ],
)
def test_where_the_runs_train_is_runs_on_and_the_old_backend_spelling_is_one_line(
    tmp_path, capsys, argv, message
):
    out = tmp_path / "out"
    assert main(["sweep", str(write_config(tmp_path)), "--out", str(out), "--no-progress", *argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert not out.exists()


def test_the_progress_bar_counts_env_steps_over_runs_and_drops_what_a_run_will_not_train(tmp_path):
    from flightuq.study.progress import SweepProgress

    plan = list(specs(write_config(tmp_path)).values())  # four runs of 400 steps
    progress = SweepProgress(plan, enabled=False)
    progress.start(FINISHED, 400)  # done before: counted, not part of this invocation's rate
    progress.finish(FINISHED, ok=True)
    progress.start(INTERRUPTED, 200)
    progress.advance(INTERRUPTED, 300)
    progress.advance(FRESH, 100)
    progress.finish(FRESH, ok=True)  # stopped early (a runaway) at 100: its other 300 steps leave the total
    progress.finish(BROKEN, ok=False)
    assert (progress.trained, progress.total) == (400 + 300 + 100, 400 + 400 + 100 + 0)
    assert (progress.done, progress.failed) == (2, 1)


# ----------------------------------------------------------------------------------------------------------
# Bundles and the Ray task's stream (in this process)


def test_bundle_ships_changed_files_and_prunes_dropped_checkpoints(tmp_path):
    src, dst = tmp_path / "src", tmp_path / "dst"
    (src / "checkpoints").mkdir(parents=True)
    (src / "metrics.jsonl").write_text("a\n")
    (src / "checkpoints" / "step_1.safetensors").write_bytes(b"1")
    data, stamp = pack(src)
    install(data, dst)
    (src / "checkpoints" / "step_1.safetensors").unlink()
    (src / "checkpoints" / "step_2.safetensors").write_bytes(b"2")
    delta, _ = pack(src, stamp)
    assert install(delta, dst) == ["checkpoints/step_2.safetensors"]  # metrics.jsonl was unchanged
    assert sorted(p.name for p in (dst / "checkpoints").iterdir()) == ["step_2.safetensors"]
    assert (dst / "metrics.jsonl").read_text() == "a\n"


def test_the_ray_task_streams_checkpoints_then_the_result_from_its_own_folder(tmp_path):
    spec = specs(write_config(tmp_path))[FRESH]
    messages = list(train_task(spec.to_dict(), None))
    kinds = [k for k, _ in messages]
    assert kinds[-1] == "final" and "partial" in kinds and kinds.index("partial") < len(kinds) - 1
    assert [p for k, p in messages if k == "step"] == [100, 200, 300, 400]
    # The first partial bundle alone is a run the driver can resume.
    partial = next(p for k, p in messages if k == "partial")
    install(partial, tmp_path / "partial")
    assert state(tmp_path / "partial", spec) == "partial"
    outcome = messages[-1][1]["outcome"]
    assert outcome["status"] == "finished" and outcome["worker"]["cwd"] != os.getcwd()
    assert gone(Path(outcome["worker"]["cwd"]))  # the task's folder is gone


@pytest.mark.parametrize("stop", [True, False])
def test_a_runaway_run_is_failed_and_done_stopped_where_asked(tmp_path, monkeypatch, stop):
    """The trainer flags the runaway (here its bounds made tiny, so the first record with a mean Q is out of
    them) and, with stop_on_runaway, stops: the run is "runaway" and done; without, it trains on to the end.
    Either way the study reads the trainer's runaway.json and counts the run as failed."""
    import dataclasses

    import flightuq.agent.train_guards as guards
    from flightuq.agent.runaway import QBounds
    from flightuq.study.data import load_run

    monkeypatch.setattr(guards, "q_bounds", lambda *a, **k: QBounds(-1e-9, 1e-9, 1e-18))
    spec = specs(write_config(tmp_path))[FRESH]
    spec = RunSpec(spec.group, spec.name, dataclasses.replace(spec.config, stop_on_runaway=stop))
    folder = tmp_path / "run"
    outcome = execute(spec, folder)
    info = json.loads((folder / "runaway.json").read_text())
    assert info["stopped"] is stop and info["q_low"] == -1e-9 and state(folder, spec) == "done"
    if stop:
        assert outcome["status"] == "runaway" and outcome["step"] == info["step"] < 400
        assert (
            "training ran away at step" in outcome["message"] and not (folder / "model.safetensors").exists()
        )
    else:
        assert outcome["status"] == "finished" and outcome["step"] == 400 and info["step"] < 400
    run = load_run(folder)
    assert run.failed and run.runaway["step"] == info["step"] and "outside [" in run.runaway["what"]


# ----------------------------------------------------------------------------------------------------------
# The local pool


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("local")
    config = write_config(root)
    out = root / "sweep"
    plan = prepare(out, config)
    interrupt(plan[BROKEN], out / "runs" / BROKEN)
    (out / "runs" / BROKEN / "checkpoints" / "step_0000000200.safetensors").write_bytes(b"torn")
    before = {
        "finished_mtime": (out / "runs" / FINISHED / "model.safetensors").stat().st_mtime_ns,
        "interrupted_records": read_lines(out / "runs" / INTERRUPTED, "metrics.jsonl"),
    }
    result = sweep(SweepOptions(config, out, runs_on="local", workers=2, progress=False), say=lambda _: None)
    return config, out, result, before


def test_local_pool_skips_finished_resumes_interrupted_and_reports_a_failure(local_sweep):
    _config, out, result, before = local_sweep
    o = result.outcomes
    assert o[FINISHED] == {"status": "skipped", "previous": "finished"}
    assert (out / "runs" / FINISHED / "model.safetensors").stat().st_mtime_ns == before["finished_mtime"]
    assert o[INTERRUPTED]["status"] == "finished" and o[INTERRUPTED]["resumed_from"] == 200
    records = read_lines(out / "runs" / INTERRUPTED, "metrics.jsonl")
    assert records[:2] == before["interrupted_records"][:2]  # the steps before the checkpoint are kept
    assert [r["step"] for r in records] == [100, 200, 300, 400]
    assert o[FRESH]["status"] == "finished" and o[FRESH]["resumed_from"] is None
    # The broken run failed with the trainer's one line; the others went on.
    assert o[BROKEN]["status"] == "failed" and "no usable checkpoint" in o[BROKEN]["message"]
    assert result.failed == [BROKEN]
    marker = json.loads((out / "runs" / FRESH / "sweep-run.json").read_text())
    assert marker["runs_on"] == "local" and marker["worker"]["pid"] != os.getpid()
    assert json.loads((out / "summary.json").read_text())[BROKEN]["status"] == "failed"
    for key in (FRESH, INTERRUPTED):
        run = out / "runs" / key
        assert (run / "model.safetensors").is_file() and (run / "buffer.npz").is_file()
        assert sorted(p.name for p in (run / "fields").iterdir()) == ["step-200.npz", "step-400.npz"]


def test_local_pool_leaves_done_runs_done_and_the_failed_one_to_try_again(local_sweep):
    config, out, _, _ = local_sweep
    plan = specs(config)
    assert {k: state(out / "runs" / k, plan[k]) for k in KEYS} == {
        FINISHED: "done",
        INTERRUPTED: "done",
        FRESH: "done",
        BROKEN: "partial",  # the next invocation tries it again (the Ray test runs one end to end)
    }


# ----------------------------------------------------------------------------------------------------------
# Ray: two "nodes" on this machine


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield cluster
    ray.shutdown()
    cluster.shutdown()


def test_ray_results_arrive_in_the_driver_folder_and_an_interrupted_run_resumes(
    ray_cluster, local_sweep, tmp_path
):
    config, local_out, _, _ = local_sweep
    out = tmp_path / "sweep"
    prepare(out, config, finished_from=local_out / "runs" / FINISHED)
    result = sweep(SweepOptions(config, out, runs_on="ray", progress=False), say=lambda _: None)
    o = result.outcomes
    assert o[FINISHED]["status"] == "skipped"
    assert o[INTERRUPTED]["status"] == "finished" and o[INTERRUPTED]["resumed_from"] == 200
    assert o[FRESH]["status"] == o[BROKEN]["status"] == "finished"
    for key in (INTERRUPTED, FRESH, BROKEN):
        worker = o[key]["worker"]
        assert worker["pid"] != os.getpid() and Path(worker["cwd"]).name.startswith("flightuq-sweep-")
        assert gone(Path(worker["cwd"]))  # trained in its own folder, removed after
        run = out / "runs" / key
        assert [r["step"] for r in read_lines(run, "metrics.jsonl")][-1] == 400
        assert (run / "buffer.npz").is_file() and (run / "fields" / "step-400.npz").is_file()
        assert sorted(p.name for p in (run / "checkpoints").iterdir())[-1] == "step_0000000400.safetensors"
    # Same seed, same result: the fresh run equals the local pool's, bit for bit.
    ray_model, local_model = model_tensors(out / "runs" / FRESH), model_tensors(local_out / "runs" / FRESH)
    assert all(torch.equal(ray_model[k], local_model[k]) for k in local_model)
    fields = [folder / "runs" / FRESH / "fields" / "step-200.npz" for folder in (out, local_out)]
    with np.load(fields[0]) as a, np.load(fields[1]) as b:
        np.testing.assert_array_equal(a["u_e"], b["u_e"])
    again = sweep(SweepOptions(config, out, runs_on="ray", progress=False), say=lambda _: None)
    assert {o["status"] for o in again.outcomes.values()} == {"skipped"}
