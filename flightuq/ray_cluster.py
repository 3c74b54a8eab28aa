"""Ray for what runs on it (a JSBSim vector env's workers, a sweep's runs): imported only when asked for,
and joined the same way by both: an instance this process already joined is used as it is, a cluster
address is checked first (one line now, not `ray.init` retrying for minutes), and a local instance gets
the CPUs asked for."""

from __future__ import annotations

import socket
from typing import Any

from flightuq.errors import ConfigError, describe


def import_ray(asked_by: str) -> Any:
    """The `ray` module, or one ConfigError line naming what asked for it (`asked_by`, e.g. "--runs-on ray")
    and the extra that installs it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"{asked_by}: Ray is not installed (pip install flightuq[ray])") from None
    return ray


def check_reachable(address: str) -> None:
    """A cluster address ("host:port" or "ray://host:port") that no one answers on: one ConfigError line.
    "auto" and "local" are Ray's to resolve."""
    if address in ("auto", "local"):
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(
            f"address {address!r}: not a Ray cluster address; allowed: host:port, ray://host:port"
        )
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as e:
        raise ConfigError(f"address {address!r}: cannot reach a Ray cluster there ({describe(e)})") from None


def join_ray(asked_by: str, address: str | None, local_cpus: int) -> tuple[Any, bool]:
    """(ray, started): the instance this process already joined, else the cluster at `address` (checked
    reachable first), else a new local instance of `local_cpus` CPUs. `started`: this call started or
    joined it, so the caller shuts it down when done."""
    ray = import_ray(asked_by)
    if ray.is_initialized():
        return ray, False
    if address is not None:
        check_reachable(address)
    try:
        ray.init(
            # "local": a new instance of its own; with no address Ray would join one that another process
            # on this machine started (`ray start`), with that one's CPUs
            address=address or "local",
            num_cpus=None if address else local_cpus,
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
        )
    except Exception as e:
        raise ConfigError(f"address {address!r}: cannot start or join Ray ({describe(e)})") from None
    return ray, True
