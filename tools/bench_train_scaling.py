"""How the training loop scales with JSBSim workers, against the env's own scaling, in one run.

For M aircraft on the JSBSim vector env with W = 1 and W = 2 local workers (one env of each, kept open):
- env alone: the env stepped with the trainer's own actions (uniform random from the agent's seed, as the
  trainer draws them before learning starts) from the trainer's reset seed, nothing else in the loop;
- training loop: `Trainer.run` on the same env, learning not started (`learning_starts` above `--steps`), so
  what it adds over the env alone is the parent's serial work per step (policy, buffer, bookkeeping, logs).
Both fly the same trajectories (the same seeds and actions) and are timed by the same clock: the period
between consecutive `step_async` calls after `WARM_STEPS` steps, and of it the serial part (outside
`step_wait`: what the caller does between two steps while the workers are idle). Printed: the median over
`--repeats` interleaved runs (which of the two goes first alternates) of the seconds per vector step, the
W2/W1 ratios of decisions/s of each, and their quotient (training-loop ratio / env-alone ratio; goal >= 0.9). The load average is printed at the start and the end:
the figures of a busy machine are not those of a quiet one.

    python tools/bench_train_scaling.py [--num-envs 8] [--steps 800] [--repeats 3] [--progress]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.spaces import to_env_action
from flightuq.agent.train import Trainer
from flightuq.envs.jsbsim_vector_env import JSBSimVectorEnv
from flightuq.registration import JSBSIM_ID

WARM_STEPS = 3  # vector steps left out of the period: the first after a reset
GOAL = 0.9
WORKERS = (1, 2)


class StepClock:
    """A vector env that records the time of every step_async; closing it leaves the env open (it is reused)."""

    def __init__(self, env: JSBSimVectorEnv) -> None:
        self.env, self.times, self.waits = env, [], []
        for name in ("num_envs", "single_observation_space", "single_action_space", "metadata"):
            setattr(self, name, getattr(env, name))

    @property
    def unwrapped(self) -> StepClock:
        return self

    def reset(self, **kwargs: Any) -> Any:
        self.times, self.waits = [], []
        return self.env.reset(**kwargs)

    def step_async(self, actions: np.ndarray) -> None:
        self.times.append(time.perf_counter())
        self.env.step_async(actions)

    def step_wait(self) -> Any:
        started = time.perf_counter()
        try:
            return self.env.step_wait()
        finally:
            self.waits.append(time.perf_counter() - started)

    def step(self, actions: np.ndarray) -> Any:
        self.step_async(actions)
        return self.step_wait()

    def get_state(self) -> None:
        return None

    def close(self) -> None:
        pass

    def period(self) -> tuple[float, float]:
        """(mean seconds between step_async calls after the warm-up, the part of them outside step_wait:
        the caller's own serial work per step)."""
        times = self.times[WARM_STEPS:]
        period = (times[-1] - times[0]) / (len(times) - 1)
        waits = self.waits[WARM_STEPS : len(self.times) - 1]
        return period, period - sum(waits) / len(waits)


def config_for(num_envs: int, steps: int, workers: int, progress: bool) -> TrainConfig:
    return TrainConfig(
        backend="jsbsim",
        env_id=JSBSIM_ID,
        num_envs=num_envs,
        total_steps=steps,
        env_workers=workers,
        progress=progress,
        agent=AgentConfig(learning_starts=steps + 1),
    )


def env_alone(clock: StepClock, config: TrainConfig) -> tuple[float, float]:
    """(seconds per vector step, of which serial in this process) of the env stepped as the trainer steps
    it before learning starts."""
    seed = config.agent.seed
    rng = np.random.default_rng(seed)
    low, high = clock.single_action_space.low, clock.single_action_space.high
    clock.reset(seed=int(seed * 1_000_003))  # the trainer's reset seed at step 0
    shape = (config.num_envs, clock.single_action_space.shape[0])
    for _ in range(-(-config.total_steps // config.num_envs)):
        clock.step(to_env_action(rng.uniform(-1.0, 1.0, shape).astype(np.float32), low, high))
    return clock.period()


def training_loop(clock: StepClock, config: TrainConfig, folder: Path) -> tuple[float, float]:
    """(seconds per vector step, of which serial in this process) of `Trainer.run` on the env, learning not
    started."""
    trainer = Trainer(config, folder, env=clock, say=lambda line: None)
    trainer.run()
    return clock.period()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=800, help="decisions per run (M per vector step)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--progress", action="store_true", help="the training loop draws its progress bar")
    args = parser.parse_args(argv)
    print(f"cores {len(os.sched_getaffinity(0))}, load average at start {os.getloadavg()}")
    clocks = {w: StepClock(JSBSimVectorEnv(args.num_envs, "paper", workers=w)) for w in WORKERS}
    alone: dict[int, list[tuple[float, float]]] = {w: [] for w in WORKERS}
    loop: dict[int, list[tuple[float, float]]] = {w: [] for w in WORKERS}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(args.repeats):
                for w in WORKERS:
                    config = config_for(args.num_envs, args.steps, w, args.progress)
                    # Alternating which goes first cancels a load that rises or falls during the run.
                    for kind in ("alone", "loop")[:: 1 if r % 2 == 0 else -1]:
                        if kind == "alone":
                            alone[w].append(env_alone(clocks[w], config))
                        else:
                            loop[w].append(training_loop(clocks[w], config, Path(tmp) / f"w{w}-{r}"))
    finally:
        for clock in clocks.values():
            clock.env.close()
    print(
        f"M = {args.num_envs} aircraft, {args.steps} decisions a run, median of {args.repeats} interleaved "
        "runs: ms per vector step [each run], and of it the serial part outside step_wait"
    )
    med: dict[tuple[str, int], float] = {}
    for kind, runs in (("env alone", alone), ("training loop", loop)):
        cells = []
        for w in WORKERS:
            med[(kind, w)] = statistics.median(p for p, _ in runs[w])
            serial = statistics.median(s for _, s in runs[w])
            each = ", ".join(f"{1e3 * p:.0f}" for p, _ in runs[w])
            cells.append(f"W={w}: {1e3 * med[(kind, w)]:.1f} [{each}] serial {1e3 * serial:.2f}")
        print(f"{kind:>14}: {'  '.join(cells)}")
    env_ratio = med[("env alone", 1)] / med[("env alone", 2)]
    loop_ratio = med[("training loop", 1)] / med[("training loop", 2)]
    quotient = loop_ratio / env_ratio
    print(f"W2/W1 decisions/s: env alone {env_ratio:.3f}, training loop {loop_ratio:.3f}")
    print(
        f"training-loop ratio / env-alone ratio = {quotient:.3f} (goal >= {GOAL}: "
        f"{'ok' if quotient >= GOAL else 'MISSED'})"
    )
    print(f"load average at end {os.getloadavg()}")


if __name__ == "__main__":
    main()
