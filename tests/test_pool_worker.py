"""A study pool's worker whose driver dies stops (flightuq/study/pool_worker.py): it gets a Ctrl-C, which
a training run takes as a stop with a checkpoint, instead of training or flying on unseen."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
DRIVER = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from flightuq.study.pool_worker import stop_when_orphaned
from support.orphan_task import wait_for_a_stop

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=stop_when_orphaned, initargs=(2.0,))
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(wait_for_a_stop, sys.argv[1])
    time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")  # a zombie has exited (its new parent may not have reaped it yet)


def test_a_worker_whose_driver_is_killed_is_interrupted_and_exits(tmp_path):
    marker = tmp_path / "interrupted"
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(REPO), str(TESTS)))}
    driver = subprocess.Popen(
        [sys.executable, str(script), str(marker)], stdout=subprocess.PIPE, text=True, env=env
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
        assert marker.read_text() == "interrupted"  # stopped by the Ctrl-C, not only by the grace's exit
    finally:
        driver.kill()
        if _alive(worker := locals().get("worker", -1)) and worker > 0:
            os.kill(worker, signal.SIGKILL)
