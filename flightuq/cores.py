"""How many cores this process may use: what the default worker counts and the recorder's placement read."""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity where the OS has one (inside a container, a
    cgroup or a Ray task that is fewer than the machine has), else the machine's cores."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
