"""Recorders in other processes: killed (SIGKILL), interrupted (Ctrl-C) and streaming to a live viewer."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from support.readback import Recording
from support.synthetic import synthetic_episode

from flightuq.cli import main
from flightuq.errors import ConfigError
from flightuq.fileio import default_file_mode
from flightuq.recording import FlightRecorder, has_footer, partial_path, repair, verify
from flightuq.recording.transport.files import rerun_executable
from flightuq.scenario import load_scenario

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent

# Logs episode 0 completely, then steps episode 1 until told to stop; prints READY and the recorder
# process's id ("None" when in-process) once episode 0 and the first 40 steps of episode 1 are on disk.
CHILD = textwrap.dedent("""
    import signal, sys, time
    # Ctrl-C as at a terminal: a shell that starts these tests as a background job (no job control) leaves
    # SIGINT ignored, children inherit that, and the Ctrl-C test would wait for a child that never stops.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from flightuq.episodes.episode import FLIGHT_SERIES
    from flightuq.recording import FlightRecorder
    from flightuq.scenario import load_scenario
    from support.synthetic import synthetic_episode

    scenario = load_scenario("paper")
    trace = synthetic_episode(scenario, 120, seed=7)
    with FlightRecorder(sys.argv[1], recording_id="child", scenario=scenario,
                        offload=sys.argv[2] == "offload") as rec:
        rec.log_episode(0, trace)
        ep = rec.episode(1, flush_every=10)
        for i in range(10**6):
            j = i % len(trace)
            ep.add_step(**{k: getattr(trace, k)[j].item() for k in FLIGHT_SERIES} | {"step": i})
            if i == 39:
                rec.flush()
                print("READY", rec.recorder_pid, flush=True)
            if i >= 39:
                time.sleep(0.01)
""")


def start_child(
    tmp_path: Path, target: Path, *, offload: bool = True
) -> tuple[subprocess.Popen[str], int | None]:
    """The script above, and its recorder process's id (None when it records in-process)."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(REPO), str(TESTS)))}
    proc = subprocess.Popen(
        [sys.executable, str(script), str(target), "offload" if offload else "in-process"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    line = proc.stdout.readline().split()
    if not line or line[0] != "READY":
        proc.kill()
        raise AssertionError(f"child did not start: {line!r} {proc.stderr.read()}")
    return proc, None if line[1] == "None" else int(line[1])


def wait_until_gone(pid: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    raise AssertionError(f"process {pid} still runs after {timeout} s")


def expected_trace():
    return synthetic_episode(load_scenario("paper"), 120, seed=7)


def test_killed_run_leaves_a_readable_file_that_repair_completes(tmp_path, capsys):
    target = tmp_path / "killed.rrd"
    proc, _ = start_child(tmp_path, target, offload=False)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not target.exists()
    partial = partial_path(target)
    assert partial.exists() and not has_footer(partial)

    r = Recording(partial)
    trace = expected_trace()
    _, points = r.points("/map/aircraft/ep0000")
    np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    steps, _ = r.points("/map/aircraft/ep0001")
    assert len(steps) >= 40 and list(steps[:40]) == list(range(40))

    assert main(["recording", "verify", str(partial)]) == 1
    assert capsys.readouterr().out == (
        f"{partial}: not valid: Missing RRD footer / no RRD manifests; "
        f"`flightuq recording repair {partial}` completes it\n"
    )
    assert main(["recording", "repair", str(partial)]) == 0
    assert capsys.readouterr().out == f"repaired {partial} -> {target}\n"
    fixed = target
    assert has_footer(fixed)
    assert fixed.stat().st_mode & 0o777 == default_file_mode()  # like every other file, not mkstemp's 0600
    assert main(["recording", "verify", str(fixed)]) == 0
    assert capsys.readouterr().out == f"{fixed}: ok\n"
    fixed_rec = Recording(fixed)
    _, points = fixed_rec.points("/map/aircraft/ep0000")
    np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    assert {v.kind for v in fixed_rec.views()} >= {"Map", "2D", "StateTimeline"}


def test_killed_parent_leaves_a_complete_file_when_offloaded(tmp_path):
    target = tmp_path / "parent_killed.rrd"
    proc, recorder_pid = start_child(tmp_path, target)
    assert recorder_pid is not None
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    wait_until_gone(recorder_pid, 30)  # it sees the pipe close, finishes the file and exits
    assert target.exists() and not partial_path(target).exists() and has_footer(target)
    ok, output = verify(target)
    assert ok, output
    r = Recording(target)
    trace = expected_trace()
    _, points = r.points("/map/aircraft/ep0000")
    np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    steps, _ = r.points("/map/aircraft/ep0001")
    assert list(steps[:40]) == list(range(40))
    assert r.text_logs("/events/run")[0]["text"].startswith("run interrupted: the parent process ended")


def test_killed_recorder_process_leaves_the_partial_and_stops_the_caller(tmp_path):
    target = tmp_path / "recorder_killed.rrd"
    proc, recorder_pid = start_child(tmp_path, target)
    assert recorder_pid is not None
    os.kill(recorder_pid, signal.SIGKILL)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert (
        stderr.strip()
        .splitlines()[-1]
        .startswith(
            "flightuq.recording.transport.child.RecorderProcessError: "
            "the recorder process ended unexpectedly (exit code -9)"
        )
    )
    assert not target.exists() and partial_path(target).exists()
    _, points = Recording(partial_path(target)).points("/map/aircraft/ep0000")
    assert len(points) == len(expected_trace())
    assert repair(partial_path(target)) == target and has_footer(target)


@pytest.mark.parametrize("offload", [True, False])
def test_ctrl_c_finalises_the_file(tmp_path, offload):
    target = tmp_path / "interrupted.rrd"
    proc, _ = start_child(tmp_path, target, offload=offload)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "KeyboardInterrupt" in stderr
    assert target.exists() and not partial_path(target).exists() and has_footer(target)
    ok, output = verify(target)
    assert ok, output
    r = Recording(target)
    steps, _ = r.points("/map/aircraft/ep0001")
    assert len(steps) > 40  # steps buffered after the last flush were sent on the way out
    np.testing.assert_array_equal(steps, np.arange(len(steps)))
    assert r.text_logs("/events/ep0001")[-1]["outcome"] == "interrupted"
    assert r.text_logs("/events/run")[0]["text"].startswith("run interrupted: KeyboardInterrupt")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"no Rerun server on port {port} after {timeout} s")


@pytest.mark.parametrize("offload", [False, True])
def test_streams_to_a_running_viewer_while_saving(tmp_path, offload):
    """`rerun --port P --save live.rrd` stands in for a viewer: it stores what it receives."""
    port = free_port()
    received = tmp_path / "received.rrd"
    server = subprocess.Popen(
        [*rerun_executable(), "--port", str(port), "--save", str(received)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for_port(port, 30)
        scenario = load_scenario("paper")
        trace = synthetic_episode(scenario, 60, seed=1)
        saved = tmp_path / "saved.rrd"
        with FlightRecorder(
            saved, recording_id="live", scenario=scenario, connect=str(port), offload=offload
        ) as rec:
            assert (rec.recorder_pid is not None) is offload
            rec.log_episode(0, trace)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # the server writes what arrives; wait until the track is in
            try:
                if len(Recording(received).points("/map/aircraft/ep0000")[1]) == len(trace):
                    break
            except Exception:
                pass
            time.sleep(0.2)
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
    for path in (saved, received):
        r = Recording(path)
        assert r.recording_id == "live"
        _, points = r.points("/map/aircraft/ep0000")
        np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    assert {v.kind for v in Recording(received).views()} >= {"Map", "2D"}  # the layout is streamed too


def test_partial_name_keeps_rrd_suffix(tmp_path):
    assert partial_path(tmp_path / "run" / "episodes.rrd") == tmp_path / "run" / "episodes.partial.rrd"


def test_spawn_without_a_display_is_one_clear_error(tmp_path, monkeypatch):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # the viewer is found beside this Python, not on PATH
    port = free_port()
    with pytest.raises(
        ConfigError, match=rf"^--rerun-spawn: the Rerun viewer did not start on port {port} "
    ) as e:
        FlightRecorder(
            tmp_path / "s.rrd", recording_id="s", scenario=load_scenario("paper"), spawn=True, spawn_port=port
        )
    assert "\n" not in str(e.value)
    assert "Failed to find Rerun Viewer executable" not in str(e.value)


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


def test_repair_command_refuses_bad_input_and_never_overwrites(tmp_path, capsys):
    """A file still being written is what a killed run leaves: copied before the recorder closes it."""
    scenario = load_scenario("paper")
    with FlightRecorder(tmp_path / "run.rrd", recording_id="r", scenario=scenario, offload=False) as rec:
        rec.log_episode(0, synthetic_episode(scenario, 30, seed=2))
        rec.flush()
        partial = tmp_path / "left.partial.rrd"
        partial.write_bytes(partial_path(rec.path).read_bytes())
    assert not has_footer(partial)

    (tmp_path / "left.rrd").write_bytes(b"an earlier result")
    assert main(["recording", "repair", str(partial)]) == 2
    assert one_line_error(capsys) == (
        f"flightuq recording: error: output {tmp_path / 'left.rrd'}: exists already; "
        "give another FILE.rrd (--out) or overwrite it (--force)"
    )
    assert (tmp_path / "left.rrd").read_bytes() == b"an earlier result"

    out = tmp_path / "fixed.rrd"
    assert main(["recording", "repair", str(partial), "--out", str(out)]) == 0
    assert has_footer(out) and partial.exists()
    _, points = Recording(out).points("/map/aircraft/ep0000")
    assert len(points) == 30
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    assert main(["recording", "repair", str(partial), "--out", str(out), "--force"]) == 0
    capsys.readouterr()

    (tmp_path / "notes.txt").write_text("not a recording\n")
    for args, message in (
        (
            [str(tmp_path / "gone.partial.rrd")],
            f"recording repair: error: FILE {tmp_path / 'gone.partial.rrd'}: no such file",
        ),
        (
            [str(tmp_path / "notes.txt")],
            f"recording: error: recording {tmp_path / 'notes.txt'}: not a .rrd file; ",
        ),
        (
            [str(partial), "--out", str(tmp_path / "x.json")],
            f"recording: error: output {tmp_path / 'x.json'}: not a .rrd name",
        ),
    ):
        assert main(["recording", "repair", *args]) == 2
        assert one_line_error(capsys).startswith(f"flightuq {message}")
    (tmp_path / "junk.rrd").write_text("tiny\n")  # Rerun reads it as an empty recording
    with pytest.raises(
        ConfigError, match=r"junk.rrd: holds no Rerun recording; allowed: a .rrd Rerun wrote$"
    ):
        repair(tmp_path / "junk.rrd")


@pytest.mark.parametrize(
    "content", [b"", b"0123456789", b"RRF2" + bytes(6)], ids=["empty", "10-bytes", "header"]
)
def test_verify_fails_a_file_rerun_reads_nothing_from(tmp_path, capsys, content):
    """`rerun rrd verify` passes them ("0 files verified without error"); that is no recording."""
    path = tmp_path / "nothing.rrd"
    path.write_bytes(content)
    assert main(["recording", "verify", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.startswith(f"{path}: not valid: ") and "repair" not in out, out
