"""Where a flight recorder logs when its caller does not say: in a child process when a core is free for
it, else in-process."""

from __future__ import annotations

import os

from flightuq.cores import usable_cores
from flightuq.errors import ConfigError
from flightuq.recording.transport.child import START_METHOD

# FLIGHTUQ_RECORDER_PROCESS=auto|on|off chooses where flight recorders log when the caller does not
# say (`offload=None`). "auto" (the default) offloads when a core is free for the child: there its Rerun
# work leaves the episode loop's core; with none free it could only take the loop's cores.
OFFLOAD_ENV = "FLIGHTUQ_RECORDER_PROCESS"
_OFFLOAD_CHOICES = {"auto": None, "on": True, "1": True, "off": False, "0": False}


def free_cores(cores: int, load_1min: float, own_busy: float) -> float:
    """Cores left idle by the other processes and by this one: the 1-minute load average less this
    process's own share of it (`own_busy`, its CPU time over its lifetime, at most 1 busy core), then
    less the core this process itself keeps busy."""
    others = max(0.0, load_1min - min(own_busy, 1.0))
    return cores - others - 1.0


def _core_free() -> bool:
    """A core is free for a recorder child right now (a forked one: a spawned child takes ~0.5 s to
    start, more than it saves in a short run)."""
    if START_METHOD != "fork" or not hasattr(os, "getloadavg"):
        return False
    t = os.times()
    own_busy = (t.user + t.system) / max(t.elapsed - _STARTED_ELAPSED, 1e-3)
    return free_cores(usable_cores(), os.getloadavg()[0], own_busy) >= 0.5


_STARTED_ELAPSED = os.times().elapsed  # ~ when this process started, for its CPU share


def default_offload() -> bool:
    """Whether to offload when not told: as FLIGHTUQ_RECORDER_PROCESS says (see OFFLOAD_ENV)."""
    value = os.environ.get(OFFLOAD_ENV, "auto").strip().lower()
    if value not in _OFFLOAD_CHOICES:
        raise ConfigError(
            f"environment variable {OFFLOAD_ENV}={value!r}: allowed values are auto, on, off (or 1, 0)"
        )
    choice = _OFFLOAD_CHOICES[value]
    return _core_free() if choice is None else choice
