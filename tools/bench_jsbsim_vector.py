"""Speed of the JSBSim vector env (`flightuq.envs.jsbsim_vector_env`), as ratios measured in the same run.

Collection alone (`vec.step` with a fixed weaving action pattern, no learner), the bundled c172p scenario,
for M = 2 and M = 4 aircraft on W = 1 and W = 2 local workers:
- dec/s: aircraft decisions per second (M per `step`);
- W2/W1: dec/s with 2 workers over 1 worker, same M (goal >= 1.8 on a 2-core machine);
- overhead: the wall time of the steps over the FDMs' own time on the critical path (per step, the largest
  of the workers' seconds inside `JSBSimDynamics.step`, i.e. the `fdm.run()` loops and the state read), minus
  one (goal <= 5 %); split into `workers` (in the workers, around the FDMs: the heading env's task, its
  observation and info, and the slice batching them) and `transport` (pipes, pickling, merging the info in
  the parent, waiting for the slower worker);
- async: `gymnasium.vector.AsyncVectorEnv` (shared memory, one process per aircraft) on the same M, the
  alternative the vector env was measured against, and its dec/s over W = 2's.
Then the start-up (construction until the workers are ready, and the first reset) of M = 2, W = 2 under
each start method. Each figure is the best of `--repeats` interleaved runs (the machine is shared; the
minimum is the least disturbed); the load average at the start and end is printed: run it on a quiet machine.

    python tools/bench_jsbsim_vector.py [--decisions 30] [--repeats 3]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import gymnasium as gym
import numpy as np

import flightuq  # noqa: F401 (registers the ids)
from flightuq.envs.jsbsim_vector_env import JSBSimVectorEnv
from flightuq.registration import JSBSIM_ID
from flightuq.scenario import load_scenario

SIZES = ((2, 1), (2, 2), (4, 1), (4, 2))  # (M, W)


def weave(k: int, m: int) -> np.ndarray:
    """Aircraft i weaves ±0.9 with period 6 decisions, phase-shifted by i."""
    return np.array([[0.9 if ((k + i) // 3) % 2 else -0.9] for i in range(m)], dtype=np.float32)


def time_vector(vec: JSBSimVectorEnv, decisions: int, seed: int) -> tuple[float, float, float]:
    """Seconds per step: wall, FDMs on the critical path, slices on the critical path."""
    vec.reset(seed=seed)
    vec.step(weave(0, vec.num_envs))  # warm: the first step after a reset
    wall = fdm = busy = 0.0
    for k in range(1, decisions + 1):
        t0 = time.perf_counter()
        vec.step(weave(k, vec.num_envs))
        wall += time.perf_counter() - t0
        fdm += max(t.fdm_s for t in vec.timings)
        busy += max(t.slice_s for t in vec.timings)
    return wall / decisions, fdm / decisions, busy / decisions


def time_async(vec: gym.vector.VectorEnv, decisions: int, seed: int) -> float:
    vec.reset(seed=seed)
    vec.step(weave(0, vec.num_envs))
    t0 = time.perf_counter()
    for k in range(1, decisions + 1):
        vec.step(weave(k, vec.num_envs))
    return (time.perf_counter() - t0) / decisions


def time_startup(scenario: object, start_method: str) -> tuple[float, float]:
    t0 = time.perf_counter()
    vec = JSBSimVectorEnv(2, scenario, workers=2, start_method=start_method)
    t1 = time.perf_counter()
    vec.reset(seed=0)
    t2 = time.perf_counter()
    vec.close()
    return t1 - t0, t2 - t1


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="paper")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    print(f"cores {os.cpu_count()}, load average at start {os.getloadavg()[0]:.2f}, scenario {scenario.name}")
    envs = {mw: JSBSimVectorEnv(mw[0], scenario, workers=mw[1]) for mw in SIZES}
    asyncs = {
        m: gym.vector.AsyncVectorEnv([lambda: gym.make(JSBSIM_ID, scenario=scenario)] * m, shared_memory=True)
        for m in (2, 4)
    }
    runs: dict[object, list[tuple[float, ...]]] = {key: [] for key in [*envs, *asyncs]}
    try:
        for r in range(args.repeats):
            for mw, vec in envs.items():
                runs[mw].append(time_vector(vec, args.decisions, seed=10 * r))
            for m, vec in asyncs.items():
                runs[m].append((time_async(vec, args.decisions, seed=10 * r),))
    finally:
        for vec in [*envs.values(), *asyncs.values()]:
            vec.close()
    best = {key: min(times) for key, times in runs.items()}  # the least disturbed run (by its wall time)
    print(
        f"{'M':>2} {'W':>2} {'dec/s':>7} {'W2/W1':>6} {'overhead':>8} {'workers':>7} {'transport':>9} "
        f"{'async dec/s':>11} {'async/W2':>8}"
    )
    for m, w in SIZES:
        wall, fdm, busy = best[(m, w)]
        rate = m / wall
        ratio = f"{best[(m, 1)][0] / wall:6.2f}" if w == 2 else f"{'':>6}"
        a = f"{m / best[m][0]:11.1f} {best[(m, 2)][0] / best[m][0]:8.2f}" if w == 2 else ""
        print(
            f"{m:>2} {w:>2} {rate:7.1f} {ratio} {wall / fdm - 1:8.1%} {busy / fdm - 1:7.1%} "
            f"{(wall - busy) / fdm:9.1%} {a}"
        )
    print(f"{'start method':>12} {'start s':>7} {'reset s':>7}   (M = 2, W = 2)")
    for method in ("fork", "forkserver", "spawn"):
        if method in mp.get_all_start_methods():
            start, reset = time_startup(scenario, method)
            print(f"{method:>12} {start:7.3f} {reset:7.3f}")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
