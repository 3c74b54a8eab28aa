"""Where a JSBSim vector env's slices run: worker processes, Ray actors, or this process.

Every transport holds one `JSBSimSlice` per worker and offers the same three calls: `call(method, args)`
starts `slice.method(*args[w])` on every worker w without waiting, `gather()` waits for all their results
(in worker order), `close()` ends the workers. A worker that raises is reported by `gather` as one
`WorkerError` line naming the worker, its aircraft and the error, after every other worker's result has been
read (so the next call starts in step); a worker that dies is reported so too, never waited on forever.

- `ProcessWorkers`: one daemon process per slice; commands (the actions) go pickled through a
  `multiprocessing` pipe, results into shared memory (`_Board`), the pipe carrying a few bytes to say they
  are there (pickling a step's ~20 small arrays cost 0.1 ms a step; the board 0.03 ms). The workers ignore
  SIGINT and SIGTERM (Ctrl-C reaches the whole process group, and a scheduler's SIGTERM may: the parent
  decides, and `close()` ends them), and each leaves when its pipe closes, so a parent that dies, even by
  SIGKILL, leaves no worker behind: with "fork" each worker closes the parent's ends of its own and the
  earlier workers' pipes.
- `RayWorkers`: one Ray actor (1 CPU) per slice, on a local Ray started for the purpose (W CPUs) or on the
  cluster at `address`; an instance this process already joined is used as it is (`flightuq.ray_cluster`;
  Ray is imported only then).
- `InlineWorkers`: the slices in this process, run at `gather` (for debugging, and the reference the
  transports are measured against).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import signal
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from flightuq.envs.jsbsim_slice import INFO_DTYPES, JSBSimSlice, SliceStep, SliceTiming, where
from flightuq.errors import FlightUQError, describe
from flightuq.ray_cluster import join_ray
from flightuq.scenario import Scenario
from flightuq.task.observation import observation_space
from flightuq.task.task import Task

POLL_S = 0.5  # how often a waiting parent checks that its workers are alive
READY_TIMEOUT_S = 120.0  # building the slices (loading the FDMs), or Ray placing its actors
CLOSE_TIMEOUT_S = 5.0
SPIN_S = 0.002  # how long a parent that has one worker's answer polls for the next before it sleeps


class WorkerError(FlightUQError):
    """A worker of a JSBSim vector env raised, died, or could not be started."""


class _Workers:
    def __init__(self, slices: list[tuple[int, int]]) -> None:
        self.slices = slices  # (first aircraft, count) per worker
        self.places: list[dict[str, Any]] = []  # `where()` of each worker, once started

    def name(self, w: int) -> str:
        first, count = self.slices[w]
        return f"JSBSim worker {w} (aircraft {first}-{first + count - 1})"


class InlineWorkers(_Workers):
    def __init__(self, scenario: Scenario, slices: list[tuple[int, int]]) -> None:
        super().__init__(slices)
        self._slices = []
        for w, (first, count) in enumerate(slices):
            try:
                self._slices.append(JSBSimSlice(scenario, first, count))
            except Exception as e:
                raise WorkerError(f"{self.name(w)}: {describe(e)}") from e
        self.places = [where() for _ in slices]
        self._pending: tuple[str, list[tuple[Any, ...]]] | None = None

    def call(self, method: str, args: list[tuple[Any, ...]]) -> None:
        self._pending = (method, args)

    def gather(self) -> list[Any]:
        assert self._pending is not None, "call() first"
        (method, args), self._pending = self._pending, None
        results = []
        for w, (s, a) in enumerate(zip(self._slices, args, strict=True)):
            try:
                results.append(getattr(s, method)(*a))
            except Exception as e:
                raise WorkerError(f"{self.name(w)}: {describe(e)}") from e
        return results

    def close(self) -> None:
        for s in self._slices:
            s.close()
        self._slices = []


class _Board:
    """One worker's `SliceStep` in shared memory: a float64 row per aircraft (observation, reward,
    terminated, truncated, the info's `INFO_DTYPES` keys, its reward terms), then the two timings. Every
    value survives the float64 round trip exactly (float32 observations, bools, int64 counters < 2**53);
    only `outcome` and `failure`, where an aircraft has one, still go through the pipe."""

    def __init__(self, raw: Any, count: int, obs_dim: int, terms: list[str]) -> None:
        self.raw, self.count, self.obs_dim, self.terms = raw, count, obs_dim, terms
        self.width = obs_dim + 3 + len(INFO_DTYPES) + len(terms)
        self.flat = np.frombuffer(raw, dtype=np.float64)
        self.rows = self.flat[: count * self.width].reshape(count, self.width)

    @staticmethod
    def size(count: int, obs_dim: int, terms: list[str]) -> int:
        return count * (obs_dim + 3 + len(INFO_DTYPES) + len(terms)) + 2

    def write(self, step: SliceStep) -> tuple[bool, dict[str, np.ndarray]]:
        m, c, info = self.rows, self.obs_dim, step.info
        m[:, :c] = step.observation
        m[:, c], m[:, c + 1], m[:, c + 2] = step.reward, step.terminated, step.truncated
        c += 3
        for j, key in enumerate(INFO_DTYPES):
            m[:, c + j] = info[key]
        c += len(INFO_DTYPES)
        for j, name in enumerate(self.terms):
            m[:, c + j] = info["reward_terms"][name]
        self.flat[-2:] = step.timing
        stepped = "outcome" in info
        objects = {
            k: info[k] for k in ("outcome", "failure") if stepped and any(v is not None for v in info[k])
        }
        return stepped, objects

    def read(self, stepped: bool, objects: dict[str, np.ndarray]) -> SliceStep:
        m, c = self.rows, self.obs_dim
        obs = m[:, :c].astype(np.float32)
        reward, terminated, truncated = m[:, c].copy(), m[:, c + 1] != 0, m[:, c + 2] != 0
        c += 3
        info: dict[str, Any] = {k: m[:, c + j].astype(t) for j, (k, t) in enumerate(INFO_DTYPES.items())}
        c += len(INFO_DTYPES)
        info["reward_terms"] = {name: m[:, c + j].copy() for j, name in enumerate(self.terms)}
        if stepped:
            for key in ("outcome", "failure"):
                info[key] = objects.get(key, np.full(self.count, None, dtype=object))
        return SliceStep(obs, reward, terminated, truncated, info, SliceTiming(*self.flat[-2:].tolist()))


def _serve(
    conn: Connection,
    inherited: list[Connection],
    scenario: Scenario,
    first: int,
    count: int,
    board: tuple[Any, int, list[str]],
) -> None:
    """A worker process: build the slice, then run the parent's commands until "close" or the pipe closes."""
    # Ctrl-C and SIGTERM are the parent's to handle (a scheduler's SIGTERM may reach the whole process
    # group): it finishes the step, checkpoints, then closes us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    for c in inherited:  # the parent's pipe ends a forked child holds: closed, so EOF means the parent left
        c.close()
    try:
        try:
            sl = JSBSimSlice(scenario, first, count)
        except Exception as e:
            conn.send(("error", describe(e)))
            return
        conn.send(("ok", where()))
        shared = _Board(board[0], count, board[1], board[2])
        while True:
            try:
                method, args = conn.recv()
            except (EOFError, OSError):
                return  # the parent is gone
            if method == "close":
                sl.close()
                conn.send(("ok", None))
                return
            try:
                value = getattr(sl, method)(*args)
                result = ("board", shared.write(value)) if isinstance(value, SliceStep) else ("ok", value)
            except Exception as e:
                result = ("error", describe(e))
            conn.send(result)
    except (BrokenPipeError, EOFError, OSError):
        return  # the parent left while this worker answered


class ProcessWorkers(_Workers):
    def __init__(self, scenario: Scenario, slices: list[tuple[int, int]], start_method: str) -> None:
        super().__init__(slices)
        ctx = mp.get_context(start_method)
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._owed = [1] * len(slices)  # answers each worker will send that are not read yet: "ready"
        obs_dim = int(np.prod(observation_space(scenario).shape))
        terms = list(Task(scenario).zero_terms())
        self._boards: list[_Board] = []
        try:
            for w, (first, count) in enumerate(slices):
                raw = ctx.RawArray("d", _Board.size(count, obs_dim, terms))
                self._boards.append(_Board(raw, count, obs_dim, terms))
                parent, child = ctx.Pipe()
                # Only a forked child inherits the parent's ends (spawn and forkserver pass `child` alone).
                inherited = [*self._conns, parent] if start_method == "fork" else []
                proc = ctx.Process(
                    target=_serve,
                    args=(child, inherited, scenario, first, count, (raw, obs_dim, terms)),
                    name=f"flightuq-jsbsim-{w}",
                    daemon=True,  # ended with the parent's interpreter at the latest
                )
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
            self.places = self._receive(READY_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self._procs]

    def call(self, method: str, args: list[tuple[Any, ...]]) -> None:
        if any(self._owed):
            # A gather interrupted (Ctrl-C caught by the caller): read the stale answers first, so this
            # call's answers are the next ones read.
            self._drain()
        for w, (conn, a) in enumerate(zip(self._conns, args, strict=True)):
            try:
                conn.send((method, a))
            except (BrokenPipeError, OSError) as e:
                raise WorkerError(f"{self.name(w)}: exited ({describe(e)})") from None
            self._owed[w] += 1

    def gather(self) -> list[Any]:
        return self._receive(None)

    def _drain(self) -> None:
        for w, conn in enumerate(self._conns):
            while self._owed[w] > 0:
                try:
                    conn.recv()
                except (EOFError, OSError):
                    raise WorkerError(f"{self.name(w)}: exited") from None
                self._owed[w] -= 1

    def _receive(self, timeout_s: float | None) -> list[Any]:
        results: list[Any] = []
        error: WorkerError | None = None
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        for w, (conn, proc) in enumerate(zip(self._conns, self._procs, strict=True)):
            if w > 0:
                # The worker before has answered, so its core is free: wait on this one there, awake for a
                # moment first (a process woken from sleep in this VM takes 0.1-0.3 ms to run again).
                until = time.perf_counter() + SPIN_S
                while not conn.poll(0) and time.perf_counter() < until:
                    pass
            try:
                while not conn.poll(POLL_S):
                    if not proc.is_alive():
                        raise WorkerError(f"{self.name(w)}: exited with code {proc.exitcode}")
                    if deadline is not None and time.monotonic() > deadline:
                        raise WorkerError(f"{self.name(w)}: no answer within {timeout_s:.0f} s")
                status, payload = conn.recv()
                self._owed[w] = max(0, self._owed[w] - 1)
            except (EOFError, OSError):
                proc.join(CLOSE_TIMEOUT_S)
                raise WorkerError(f"{self.name(w)}: exited with code {proc.exitcode}") from None
            if status == "error":
                error = error or WorkerError(f"{self.name(w)}: {payload}")
            results.append(self._boards[w].read(*payload) if status == "board" else payload)
        if error is not None:
            raise error
        return results

    def close(self) -> None:
        for conn in self._conns:
            with contextlib.suppress(OSError):
                conn.send(("close", ()))
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        for proc in self._procs:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.kill()  # SIGTERM is ignored (see `_serve`)
                proc.join(CLOSE_TIMEOUT_S)
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []


class RayWorkers(_Workers):
    def __init__(self, scenario: Scenario, slices: list[tuple[int, int]], address: str | None) -> None:
        super().__init__(slices)
        ray, self._started = join_ray("workers_on 'ray'", address, len(slices))
        self._ray = ray
        actor = ray.remote(num_cpus=1, max_restarts=0)(JSBSimSlice)
        self._actors = [actor.remote(scenario, first, count) for first, count in slices]
        self._refs: list[Any] = []
        try:
            self._refs = [a.where.remote() for a in self._actors]
            self.places = self._get(READY_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    def call(self, method: str, args: list[tuple[Any, ...]]) -> None:
        self._refs = [getattr(a, method).remote(*x) for a, x in zip(self._actors, args, strict=True)]

    def gather(self) -> list[Any]:
        return self._get(None)

    def _get(self, timeout_s: float | None) -> list[Any]:
        ray, refs, self._refs = self._ray, self._refs, []
        results: list[Any] = []
        error: WorkerError | None = None
        for w, ref in enumerate(refs):
            try:
                results.append(ray.get(ref, timeout=timeout_s))
            except ray.exceptions.GetTimeoutError:
                error = error or WorkerError(
                    f"{self.name(w)}: no Ray actor of 1 CPU started within {timeout_s:.0f} s (is the cluster full?)"
                )
            except ray.exceptions.RayError as e:  # the method raised (Ray wraps it) or the actor died
                error = error or WorkerError(f"{self.name(w)}: {describe(getattr(e, 'cause', None) or e)}")
        if error is not None:
            raise error
        return results

    def close(self) -> None:
        ray = self._ray
        for a in self._actors:
            with contextlib.suppress(Exception):
                ray.kill(a)
        self._actors = []
        if self._started and ray.is_initialized():
            ray.shutdown()
