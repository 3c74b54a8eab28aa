"""The training run folder and its protections: the lock against a second trainer, a foreign folder, an
unwritable one, a full disk, SIGTERM treated as Ctrl-C, budgets that would learn nothing, and --init-from
taking the parent's network shape."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

import flightuq.agent.checkpoint as checkpoint
from flightuq.agent.checkpoint import checkpoint_paths
from flightuq.agent.train_folder import foreign_entries
from flightuq.cli import build_parser, main
from flightuq.fileio import atomic_open, atomic_write
from flightuq.run_files import CONFIG_FILE, LOCK_FILE

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]
TINY = ["--num-envs", "2", "--ensemble", "2", "--hidden", "8", "--batch-size", "32", "--no-progress"]


def tiny_args(steps: int = 600, learning_starts: int = 100, **options: str) -> list[str]:
    extra = [w for k, v in options.items() for w in (f"--{k.replace('_', '-')}", v)]
    return ["train", "--steps", str(steps), "--learning-starts", str(learning_starts), *TINY, *extra]


def one_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err.strip()


def subprocess_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def wait_for(condition, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.time() + timeout_s
    while not condition():
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else "exited"
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)


# --------------------------------------------------------------------------------------------------
# A second trainer on the same folder


def test_a_second_train_on_a_folder_another_process_trains_in_is_refused_and_a_killed_one_frees_it(
    tmp_path, capsys
):
    out = tmp_path / "twin"
    args = tiny_args(steps=10_000_000, checkpoint_every="100000000", out=str(out))
    first = subprocess.Popen(
        [sys.executable, "-m", "flightuq.cli", *args],
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(lambda: (out / CONFIG_FILE).is_file(), first)
        config = (out / CONFIG_FILE).read_bytes()
        assert main([*args[:-2], "--seed", "7", "--out", str(out)]) == 2
        line = one_line(capsys)
        assert f"--out {out}: another training run is writing there (process {first.pid})" in line
        assert main(["train", "--resume", str(out), "--no-progress"]) == 2
        assert f"--resume {out}: another training run is writing there" in one_line(capsys)
        assert (out / CONFIG_FILE).read_bytes() == config  # the refused starts wrote nothing
    finally:
        first.kill()  # SIGKILL: no clean-up runs; the kernel drops the lock with the process
        first.wait()
    # No checkpoint came before the kill, so the same start may begin again, now that the lock is free.
    assert main([*tiny_args(steps=400), "--out", str(out)]) == 0
    assert "starting it again" in capsys.readouterr().err
    assert json.loads((out / CONFIG_FILE).read_text())["total_steps"] == 400


# --------------------------------------------------------------------------------------------------
# Folders that are not a run's


def test_train_into_a_folder_of_other_files_is_refused_before_anything_is_written(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "README.md").write_text("# notes\n")
    (docs / "figures").mkdir()
    assert main([*tiny_args(), "--out", str(docs)]) == 2
    line = one_line(capsys)
    assert f"--out {docs}: not a flightuq run folder (it holds README.md, figures)" in line
    assert sorted(p.name for p in docs.iterdir()) == ["README.md", "figures"]


def test_a_folder_holding_only_what_a_run_writes_is_not_foreign(tmp_path):
    folder = tmp_path / "start"
    folder.mkdir()
    assert foreign_entries(folder) == []
    (folder / LOCK_FILE).write_text("")
    (folder / "checkpoints").mkdir()
    (folder / ".config.json.k3j2.tmp").write_text("")  # left by a writer killed before its rename
    assert foreign_entries(folder) == []
    (folder / "notes.txt").write_text("")
    assert foreign_entries(folder) == ["notes.txt"]


@pytest.mark.parametrize("where", ["under a file", "/proc"])
def test_an_out_folder_that_cannot_be_made_is_one_line_and_exit_2(tmp_path, capsys, where):
    if where == "/proc" and not Path("/proc/self").is_dir():
        pytest.skip("no /proc here")
    if where == "under a file":
        (tmp_path / "file").write_text("")
        out = tmp_path / "file" / "run"
    else:
        out = Path("/proc/flightuq-run")
    assert main([*tiny_args(), "--out", str(out)]) == 2
    assert f"--out {out}: cannot make the folder (" in one_line(capsys)
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# A full disk


def test_a_full_disk_at_a_checkpoint_is_one_line_leaves_no_partial_file_and_resumes_exactly(
    tmp_path, capsys, monkeypatch
):
    """The third checkpoint's write (step 300) fails with ENOSPC half-way through its temporary file: one
    line naming the last good checkpoint (step 200), no temporary file, no unpaired buffer of step 300;
    `--resume` continues from step 200 and ends as the run that never failed."""
    args = tiny_args(steps=500, checkpoint_every="100", keep_checkpoints="2")
    assert main([*args, "--out", str(tmp_path / "straight")]) == 0
    capsys.readouterr()
    calls: list[Path] = []

    def full_disk(path, data) -> None:
        if Path(path).parent.name == "checkpoints":
            calls.append(Path(path))
            if len(calls) == 3:
                with atomic_open(path) as f:
                    f.write(data[: len(data) // 2])
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        atomic_write(path, data)

    monkeypatch.setattr(checkpoint, "atomic_write", full_disk)
    out = tmp_path / "full"
    assert main([*args, "--out", str(out)]) == 2
    line = one_line(capsys)
    assert f"--out {out}: cannot write ({os.strerror(errno.ENOSPC)}) at step 300" in line
    assert f"last good checkpoint: step 200; once there is space, `flightuq train --resume {out}`" in line
    assert [p.name for p in out.rglob("*.tmp")] == []
    assert [step for step, _, _ in checkpoint_paths(out)] == [200, 100]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "buffer_0000000100.npz",
        "buffer_0000000200.npz",
        "step_0000000100.safetensors",
        "step_0000000200.safetensors",
    ]
    monkeypatch.undo()
    assert main(["train", "--resume", str(out), "--no-progress"]) == 0
    assert "from step_0000000200.safetensors (step 200)" in capsys.readouterr().err
    a, b = (load_file(tmp_path / run / "model.safetensors") for run in ("straight", "full"))
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


# --------------------------------------------------------------------------------------------------
# SIGTERM


@pytest.mark.parametrize("backend", ["kinematic", "jsbsim"])
def test_sigterm_stops_train_at_a_step_with_a_checkpoint_and_exit_143(tmp_path, backend):
    """The signal sent to the whole process group, as a scheduler may (the JSBSim workers get it too and
    ignore it): the trainer checkpoints the step it is at, says how to continue and exits 143; the resume
    continues from that very step."""
    out = tmp_path / "run"
    workers = {"backend": "jsbsim", "env_workers": "2"} if backend == "jsbsim" else {}
    args = tiny_args(steps=10_000_000, log_every="20", checkpoint_every="100000000", **workers, out=str(out))
    proc = subprocess.Popen(
        [sys.executable, "-m", "flightuq.cli", *args],
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for(lambda: (out / "metrics.jsonl").is_file() and (out / "metrics.jsonl").read_text(), proc)
        os.killpg(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    [(step, _, _)] = checkpoint_paths(out)  # the signal's own (the periodic ones are far off)
    lines = err.strip().splitlines()
    assert any(line.startswith("SIGTERM: stopping after this step with a checkpoint") for line in lines)
    assert lines[-1] == (
        f"flightuq train: terminated (SIGTERM) at step {step}; `flightuq train --resume {out}` continues "
        f"from its checkpoint at step {step}"
    )
    done = subprocess.run(
        [sys.executable, "-m", "flightuq.cli", "train", "--resume", str(out), "--steps", str(step + 50)],
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert f"(step {step})" in done.stderr


# --------------------------------------------------------------------------------------------------
# Budgets that learn nothing


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--steps", "1000"], "--steps 1000 is not above --learning-starts 2000"),
        (
            ["train", "--backend", "jsbsim", "--steps", "1000"],
            "--steps 1000 is not above --learning-starts 2000",
        ),
        (
            ["train", "--steps", "300", "--learning-starts", "300"],
            "--steps 300 is not above --learning-starts 300",
        ),
        (["demo", "--steps", "10"], "--steps 10 is not above the agent's learning_starts 2000"),
    ],
)
def test_a_budget_at_or_below_learning_starts_is_refused_before_anything_starts(
    tmp_path, capsys, args, message
):
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    line = one_line(capsys)
    assert message in line and "would learn nothing" in line
    assert not out.exists()


# --------------------------------------------------------------------------------------------------
# --init-from: the parent's network shape


@pytest.fixture(scope="module")
def parent(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "parent"
    assert main([*tiny_args(steps=300), "--ensemble", "3", "--hidden", "8", "8", "--out", str(out)]) == 0
    return out


def configured(*argv: str):
    from flightuq.agent.options import configure

    return configure(build_parser().parse_args(["train", *argv]))[0]


def test_init_from_takes_the_parents_network_shape_unless_given(parent):
    agent = configured("--init-from", str(parent)).agent
    assert (agent.ensemble_size, agent.hidden_sizes) == (3, (8, 8))
    agent = configured("--init-from", str(parent), "--hidden", "16").agent
    assert (agent.ensemble_size, agent.hidden_sizes) == (3, (16,))
    assert configured("--init-from", str(parent), "--ensemble", "4").agent.ensemble_size == 4


def test_a_fine_tune_of_a_three_critic_parent_trains_without_repeating_its_shape(parent, tmp_path, capsys):
    child = tmp_path / "child"
    args = [
        "train",
        "--init-from",
        str(parent),
        "--steps",
        "200",
        "--learning-starts",
        "100",
        "--no-progress",
    ]
    assert main([*args, "--num-envs", "2", "--batch-size", "32", "--out", str(child)]) == 0
    saved = json.loads((child / CONFIG_FILE).read_text())["agent"]
    assert (saved["ensemble_size"], saved["hidden_sizes"]) == (3, [8, 8])
    capsys.readouterr()
    assert main([*args, "--ensemble", "2", "--out", str(tmp_path / "other")]) == 2
    line = one_line(capsys)
    assert (
        "its networks are 3 critics of hidden [8, 8], this run's 2 of [8, 8] (--ensemble, --hidden)" in line
    )


def test_a_fine_tune_at_or_below_learning_starts_says_the_parent_would_come_out_unchanged(
    parent, tmp_path, capsys
):
    assert main(["train", "--init-from", str(parent), "--steps", "1000", "--out", str(tmp_path / "c")]) == 2
    line = one_line(capsys)
    assert "--steps 1000 is not above --learning-starts 2000" in line
    assert "the parent's weights would come out unchanged" in line
