"""A study pool's worker whose driver dies stops (flightuq/study/pool_worker.py): it gets a Ctrl-C (SIGTERM
where SIGINT is ignored), which a training run takes as a stop with a checkpoint, instead of training or
flying on unseen."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
DRIVER = """
import os, signal, sys, time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from flightuq.study.pool_worker import stop_when_orphaned
from support.orphan_task import stop_as_training_does

if __name__ == "__main__":
    if sys.argv[2] == "background":  # as a shell starts a background job: workers inherit it
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    else:  # as a shell starts a foreground job, whatever this test run was started as (under nohup: ignored)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=stop_when_orphaned, initargs=(2.0,))
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(stop_as_training_does, sys.argv[1])
    time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has exited (its new parent may not have reaped it yet)


@pytest.mark.parametrize(("started", "stopped_by"), [("foreground", "SIGINT"), ("background", "SIGTERM")])
def test_a_worker_whose_driver_is_killed_is_stopped_and_exits(tmp_path, started, stopped_by):
    marker = tmp_path / "stopped"
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(REPO), str(TESTS)))}
    driver = subprocess.Popen(
        [sys.executable, str(script), str(marker), started], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        worker = int(driver.stdout.readline())
        time.sleep(2)  # the task is asleep in the worker
        assert _alive(worker) and not marker.exists()
        driver.send_signal(signal.SIGKILL)  # no cleanup in the driver: only the worker's watch can act
        driver.wait()
        deadline = time.monotonic() + 60  # the watch polls each second, the grace after its Ctrl-C is 2 s
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not _alive(worker)
        assert (
            marker.read_text() == stopped_by
        )  # stopped as a training run stops, not only by the grace's exit
    finally:
        driver.kill()
        if _alive(worker := locals().get("worker", -1)) and worker > 0:
            os.kill(worker, signal.SIGKILL)
