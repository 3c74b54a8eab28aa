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


class InterruptedRay:
    """A Ray whose tasks start and whose first wait is a Ctrl-C: records what the driver cancels."""

    def __init__(self) -> None:
        self.cancelled: list[int] = []
        self.started: list[int] = []
        self.shut_down = False

    def remote(self, **options):
        def decorate(fn):
            return SimpleNamespace(
                remote=lambda *args: self.started.append(len(self.started)) or self.started[-1]
            )

        return decorate

    def wait(self, pending, **kwargs):
        raise KeyboardInterrupt

    def cancel(self, ref, force):
        assert force
        self.cancelled.append(ref)

    def shutdown(self):
        self.shut_down = True


def test_ctrl_c_cancels_every_started_task_of_a_sweep_and_of_the_safety_study(monkeypatch, tmp_path):
    """On an external cluster a task nobody cancels runs on after the driver stopped: both Ray paths
    cancel every task they started before the interrupt leaves, and shut down the instance they started."""
    from flightuq.study import remote
    from flightuq.study.pool import Job as SweepJob
    from flightuq.study.safety import jobs as safety_jobs

    sweep_ray = InterruptedRay()
    monkeypatch.setattr(remote, "join_ray", lambda *args: (sweep_ray, True))
    spec = SimpleNamespace(key="main/seed=0", to_dict=dict)  # the task never runs: only sent
    sweep = [SweepJob(spec, tmp_path / f"run{i}") for i in range(3)]
    with pytest.raises(KeyboardInterrupt):
        remote.run_ray(sweep, address=None, workers=2, cpus_per_run=1, progress=None, on_done=None)
    assert sweep_ray.cancelled == sweep_ray.started == [0, 1, 2] and sweep_ray.shut_down

    safety_ray = InterruptedRay()
    monkeypatch.setattr("flightuq.ray_cluster.join_ray", lambda *args: (safety_ray, False))
    monkeypatch.setattr("flightuq.study.bundle.pack", lambda run: (b"", {}))
    config = tmp_path / "safety.toml"
    config.write_text("")
    flights = [safety_jobs.Job(f"agent{i}", str(tmp_path / "agent"), "paper", ("policy",)) for i in range(2)]
    with pytest.raises(KeyboardInterrupt):
        safety_jobs.run_jobs(flights, config=config, folder=tmp_path, runs_on="ray", workers=2, say=print)
    assert safety_ray.cancelled == safety_ray.started == [0, 1] and not safety_ray.shut_down
