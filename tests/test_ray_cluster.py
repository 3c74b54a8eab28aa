"""The cores this process may use, and joining Ray the one way both of its users do (a fake `ray` module
records what is asked of it; the sweep and vector-env tests join a real one)."""

from __future__ import annotations

import os
import sys
from types import SimpleNamespace

import pytest

from flightuq.cores import usable_cores
from flightuq.errors import ConfigError
from flightuq.ray_cluster import import_ray, join_ray


def test_usable_cores_are_the_affinity_else_the_machine_s(monkeypatch):
    if hasattr(os, "sched_getaffinity"):
        assert usable_cores() == len(os.sched_getaffinity(0))
        monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 3, 5})
        assert usable_cores() == 3
        monkeypatch.delattr(os, "sched_getaffinity")
    monkeypatch.setattr(os, "cpu_count", lambda: 7)
    assert usable_cores() == 7
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # undeterminable
    assert usable_cores() == 1


def fake_ray(monkeypatch, initialized: bool) -> SimpleNamespace:
    ray = SimpleNamespace(inits=[])
    ray.is_initialized = lambda: initialized
    ray.init = lambda **kwargs: ray.inits.append(kwargs)
    monkeypatch.setitem(sys.modules, "ray", ray)
    return ray


def test_an_instance_already_joined_is_used_as_it_is(monkeypatch):
    ray = fake_ray(monkeypatch, initialized=True)
    assert join_ray("--runs-on ray", "127.0.0.1:1", 4) == (ray, False)  # not even the address is tried
    assert ray.inits == []


def test_a_local_instance_gets_the_cpus_asked_for_and_a_cluster_its_own(monkeypatch):
    ray = fake_ray(monkeypatch, initialized=False)
    assert join_ray("--runs-on ray", None, 3) == (ray, True)
    assert ray.inits[-1]["address"] == "local" and ray.inits[-1]["num_cpus"] == 3
    assert join_ray("--runs-on ray", "auto", 3) == (ray, True)  # Ray's own name: not checked here
    assert ray.inits[-1]["address"] == "auto" and ray.inits[-1]["num_cpus"] is None


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("127.0.0.1:1", r"^address '127\.0\.0\.1:1': cannot reach a Ray cluster there \("),
        ("head", r"^address 'head': not a Ray cluster address; allowed: host:port, ray://host:port$"),
    ],
)
def test_a_bad_cluster_address_is_one_line_before_ray_init(monkeypatch, address, message):
    ray = fake_ray(monkeypatch, initialized=False)
    with pytest.raises(ConfigError, match=message):
        join_ray("workers_on 'ray'", address, 2)
    assert ray.inits == []


def test_ray_failing_to_start_is_one_line(monkeypatch):
    ray = fake_ray(monkeypatch, initialized=False)

    def refuse(**kwargs):
        raise RuntimeError("no\nroom")

    ray.init = refuse
    with pytest.raises(
        ConfigError, match=r"^address None: cannot start or join Ray \(RuntimeError: no room\)$"
    ):
        join_ray("--runs-on ray", None, 2)


def test_missing_ray_names_what_asked_for_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(
        ConfigError, match=r"^workers_on 'ray': Ray is not installed \(pip install flightuq\[ray\]\)$"
    ):
        import_ray("workers_on 'ray'")
