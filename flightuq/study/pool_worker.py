"""What every study pool's worker process runs first: one torch thread, and a stop if its driver dies."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time

POLL_S = 1.0
# After the Ctrl-C: a training step and its checkpoint take seconds. Then the worker, its task over, would
# wait for the next one on its queue forever.
ORPHAN_GRACE_S = 30.0


def stop_when_orphaned(grace_s: float = ORPHAN_GRACE_S) -> None:
    """Worker initializer: stop this worker once the driver that spawned it is gone.

    A Ctrl-C in a terminal reaches every process of the group, but a driver stopped alone (SIGTERM to its
    pid, SIGKILL, a crash) would leave its workers training or flying on for minutes, unseen, beside the
    next run of the study. A daemon thread watches the parent pid; when it changes the worker gets a SIGINT,
    which a training run takes as Ctrl-C (it stops at a step boundary with a checkpoint, so the study
    resumes it), or SIGTERM where SIGINT is ignored (a study started in the background by a shell), which it
    takes the same way; the worker exits `grace_s` later."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_S)
        ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGTERM if ignored else signal.SIGINT)
        time.sleep(grace_s)
        os._exit(1)

    threading.Thread(target=watch, name="stop-when-orphaned", daemon=True).start()


def init_worker() -> None:
    """A pool worker's initializer: one torch thread, and a stop if the driver dies."""
    stop_when_orphaned()
    one_torch_thread()


def one_torch_thread() -> None:
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # already set in this process
        torch.set_num_interop_threads(1)
