"""The JSBSim vector env: single-env trajectories whatever the workers, kinematic info layout, workers' life."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flightuq  # noqa: F401 (registers the ids)
from flightuq.envs.jsbsim_env import HeadingJSBSimEnv
from flightuq.envs.jsbsim_slice import INFO_DTYPES
from flightuq.envs.jsbsim_vector_env import JSBSimVectorEnv
from flightuq.envs.workers import WorkerError
from flightuq.errors import ConfigError, FlightUQError
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID, make_vector_env
from flightuq.scenario import load_scenario

M = 3
SEED = 40
# 5 decisions with max_decisions = 3: truncated at the 3rd, reset at the 4th, flying again at the 5th.
ACTIONS = np.array(
    [
        [[0.8], [-0.3], [0.1]],
        [[-1.0], [0.5], [0.9]],
        [[0.2], [0.2], [-0.7]],
        [[1.0], [1.0], [1.0]],
        [[-0.6], [0.0], [0.4]],
    ],
    dtype=np.float32,
)


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def scenario():
    paper = load_scenario("paper")
    return dataclasses.replace(paper, timing=dataclasses.replace(paper.timing, max_decisions=3))


def vec_rollout(vec: gym.vector.VectorEnv, actions: np.ndarray = ACTIONS) -> list:
    try:
        out = [vec.reset(seed=SEED)]
        for a in actions:
            vec.step_async(a)
            out.append(vec.step_wait())
        return out
    finally:
        vec.close()


def single_rollout(scenario, seed: int, actions: np.ndarray) -> list:
    """What next-step autoreset means for one env: after the end, the next step is a reset with reward 0."""
    env = HeadingJSBSimEnv(scenario)
    out = [env.reset(seed=seed)]
    done = False
    for a in actions:
        if done:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
            done = False
        else:
            out.append(env.step(a))
            done = out[-1][2] or out[-1][3]
    return out


@pytest.fixture(scope="module")
def rollouts(scenario):
    runs = {
        "local W=1": vec_rollout(JSBSimVectorEnv(M, scenario, workers=1)),
        "local W=2": vec_rollout(JSBSimVectorEnv(M, scenario, workers=2)),
        "forkserver W=2": vec_rollout(JSBSimVectorEnv(M, scenario, workers=2, start_method="forkserver")),
        "inline W=2": vec_rollout(JSBSimVectorEnv(M, scenario, workers=2, workers_on="inline")),
    }
    singles = [single_rollout(scenario, SEED + i, ACTIONS[:, i]) for i in range(M)]
    return runs, singles


def assert_same_as_singles(run: list, singles: list) -> None:
    for t, vec_step in enumerate(run):
        obs, info = vec_step[0], vec_step[-1]
        for i, single in enumerate(singles):
            s_obs, s_info = single[t][0], single[t][-1]
            np.testing.assert_array_equal(obs[i], s_obs)
            if t > 0:
                assert vec_step[1][i] == single[t][1]  # reward, exactly
                assert (vec_step[2][i], vec_step[3][i]) == (single[t][2], single[t][3])
            for key in INFO_DTYPES:
                assert info[key][i] == s_info[key], (t, i, key)
            for key, value in s_info["reward_terms"].items():
                assert info["reward_terms"][key][i] == value
            if t > 0:
                assert info["_outcome"][i] == ("outcome" in s_info)
                assert info["outcome"][i] == s_info.get("outcome")


def test_trajectories_equal_single_envs_across_an_autoreset_for_every_transport(rollouts):
    runs, singles = rollouts
    assert [s[3][3] for s in singles] == [True] * M  # truncated at the 3rd decision …
    assert [s[4][-1]["decision"] for s in singles] == [0] * M  # … reset at the 4th
    for run in runs.values():
        assert_same_as_singles(run, singles)
    assert not np.array_equal(runs["local W=1"][-1][0][0], runs["local W=1"][-1][0][1])


def test_results_do_not_depend_on_the_number_of_workers(rollouts):
    runs, _ = rollouts
    one, two = runs["local W=1"], runs["local W=2"]
    for a, b in zip(one, two, strict=True):
        for x, y in zip(a[:-1], b[:-1], strict=True):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype


def test_info_is_batched_as_the_kinematic_vector_env_batches_it(rollouts, scenario):
    runs, _ = rollouts
    kin = gym.make_vec(KINEMATIC_ID, num_envs=M, vectorization_mode="vector_entry_point", scenario=scenario)
    k_reset = kin.reset(seed=SEED)
    k_steps = [kin.step(a) for a in ACTIONS]
    run = runs["local W=2"]

    def layout(info: dict) -> dict:
        return {
            k: (v.dtype, v.shape) if isinstance(v, np.ndarray) else layout(v)
            for k, v in info.items()
            if k != "turbulence_level"  # the kinematic model's own integer type: compared below
        }

    assert layout(run[0][1]) == layout(k_reset[1])
    for t in range(1, len(run)):
        assert layout(run[t][-1]) == layout(k_steps[t - 1][-1])
        assert run[t][0].dtype == k_steps[t - 1][0].dtype and run[t][1].dtype == k_steps[t - 1][1].dtype
    assert np.issubdtype(run[1][-1]["turbulence_level"].dtype, np.integer)
    ended = run[3][-1]
    assert ended["_outcome"].all() and list(ended["outcome"]) == ["truncated"] * M
    assert not run[4][-1]["_outcome"].any() and "failure" not in ended


def test_a_failure_is_in_info_masked_to_the_aircraft_that_failed(scenario):
    vec = JSBSimVectorEnv(2, scenario, workers=2, workers_on="inline")
    try:
        vec.reset(seed=2)
        vec.workers._slices[1].envs[0].dynamics.fdm["fcs/elevator-cmd-norm"] = float("nan")
        _, _, terminated, _, info = vec.step(np.zeros((2, 1), dtype=np.float32))
    finally:
        vec.close()
    assert list(terminated) == [False, True]
    assert list(info["_failure"]) == [False, True] and info["failure"][1] == "nan"
    assert list(info["outcome"]) == [None, "failure"]


def allow_cores(monkeypatch, n: int) -> None:
    """This process may use n cores, however the platform says so: its CPU affinity where it has one, else
    the CPU count (a platform without affinity gets one patched in, which the code then reads)."""
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(n)), raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: n)


def test_make_vec_and_make_vector_env_pass_the_worker_options(scenario, monkeypatch):
    allow_cores(monkeypatch, 2)  # workers default: the usable cores (2 < 3 aircraft)
    vec = gym.make_vec(
        JSBSIM_ID, num_envs=3, vectorization_mode="vector_entry_point", scenario=scenario, workers_on="inline"
    )
    try:
        assert vec.unwrapped.slices == [(0, 2), (2, 1)]
        assert vec.unwrapped.get_state() is None
    finally:
        vec.close()
    allow_cores(monkeypatch, 16)  # ... capped at num_envs (16 > 2 aircraft)
    vec = make_vector_env(JSBSIM_ID, 2, scenario, workers=None, workers_on="inline", address=None)
    try:
        assert vec.unwrapped.slices == [(0, 1), (1, 1)] and vec.unwrapped.workers_on == "inline"
    finally:
        vec.close()
    with pytest.raises(ConfigError, match=r"^workers: flightuq/HeadingKinematic-v0 steps in this process"):
        make_vector_env(KINEMATIC_ID, 2, scenario, workers=2)
    assert make_vector_env(KINEMATIC_ID, 2, scenario, workers=None).num_envs == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"workers": 0}, r"^workers 0: allowed an integer from 1 to num_envs \(2\)"),
        ({"workers": 3}, r"^workers 3: allowed an integer from 1 to num_envs \(2\)"),
        ({"workers_on": "threads"}, r"^workers_on 'threads': allowed: local, ray, inline$"),
        ({"address": "head:6379"}, r"^address 'head:6379': .*only with workers_on 'ray'$"),
        ({"start_method": "magic"}, r"^start_method 'magic': allowed with workers_on 'local': "),
    ],
)
def test_bad_options_are_one_line_naming_the_option(scenario, kwargs, message):
    with pytest.raises(ConfigError, match=message) as e:
        JSBSimVectorEnv(2, scenario, **kwargs)
    assert "\n" not in str(e.value)


def test_a_worker_that_raises_is_one_line_and_the_env_goes_on(scenario):
    vec = JSBSimVectorEnv(2, scenario, workers=2)
    try:
        with pytest.raises(
            WorkerError, match=r"^JSBSim worker 0 \(aircraft 0-0\): ConfigError: reset options"
        ) as e:
            vec.reset(seed=1, options={"altitude_m": 3.0})
        assert isinstance(e.value, FlightUQError) and "\n" not in str(e.value)
        obs, _ = vec.reset(seed=1)  # both workers answered: the next call is in step
        assert obs.shape == (2, *vec.single_observation_space.shape)
        vec.step_async(np.zeros((2, 1), dtype=np.float32))
        with pytest.raises(gym.error.AlreadyPendingCallError):
            vec.step_async(np.zeros((2, 1), dtype=np.float32))
        vec.step_wait()
        vec.step_async(np.zeros((2, 1), dtype=np.float32))
        vec._pending = False  # what a step_wait interrupted (Ctrl-C) before it read the answers leaves
        again, _ = vec.reset(seed=1)  # the stale step answers are read first: these are the reset's
        np.testing.assert_array_equal(again, obs)
        os.kill(vec.workers.pids[1], signal.SIGKILL)
        with pytest.raises(WorkerError, match=r"^JSBSim worker 1 \(aircraft 1-1\): exited"):
            vec.step(np.zeros((2, 1), dtype=np.float32))
    finally:
        vec.close()


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return "\nState:\tZ" in state  # ended, waiting for init to reap it


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_close_and_a_killed_parent_leave_no_worker_processes(scenario, tmp_path):
    vec = JSBSimVectorEnv(2, scenario, workers=2)
    pids = vec.workers.pids
    vec.close()
    assert all(_gone(p) for p in pids)
    script = textwrap.dedent(
        """
        import sys, time
        from flightuq.envs.jsbsim_vector_env import JSBSimVectorEnv
        vec = JSBSimVectorEnv(2, "paper", workers=2)
        print(*vec.workers.pids, flush=True)
        time.sleep(60)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and not any(_gone(p) for p in pids)
        parent.kill()
        parent.wait()
        deadline = time.monotonic() + 10.0
        while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert all(_gone(p) for p in pids)
    finally:
        parent.kill()


# ----------------------------------------------------------------------------------------------------------
# Ray: two "nodes" on this machine


def test_an_unreachable_ray_address_is_one_line(scenario):
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        pytest.skip("this process already joined a Ray")
    with pytest.raises(ConfigError, match=r"^address '127\.0\.0\.1:1': cannot reach a Ray cluster there"):
        JSBSimVectorEnv(2, scenario, workers_on="ray", address="127.0.0.1:1")


def test_ray_actors_on_two_nodes_fly_the_transitions_of_local_workers(rollouts, scenario):
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        vec = JSBSimVectorEnv(M, scenario, workers=2, workers_on="ray", address=cluster.address)
        places = vec.workers.places
        run = vec_rollout(vec)
        assert not ray.is_initialized()  # it started Ray's driver, so close() shut it down
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()
    assert len({p["pid"] for p in places}) == 2 and os.getpid() not in {p["pid"] for p in places}
    _, singles = rollouts
    assert_same_as_singles(run, singles)
