"""Overlap of the learner's gradient steps with the workers' env step (the training loop's floor).

On the stand-in for a worker-stepped env (`tests/support/worker_stepped_env.py`: each step takes
T_env of wall time from step_async, the learner free meanwhile), trains the real agent with overlap on and
off and prints, per run: the wall time per env step (the loop's period, from the step_async times after
learning starts), T_learn (the time in gradient steps per env step, measured in the same run), and
wall / max(T_env, T_learn). Floor: <= 1.2 with overlap. T_env defaults to the T_learn measured first, the
case where overlap gains most (off it tends to 2).

With --jsbsim W, the same on the real JSBSim vector env with W local workers; T_env is then measured by
stepping it alone (step_async + step_wait, random actions) before the two runs.

    .venv/bin/python tools/bench_train_overlap.py [--env-step-ms T] [--num-envs 8] [--steps 4000]
    .venv/bin/python tools/bench_train_overlap.py --jsbsim 2 [--steps 2000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.train import Trainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the stand-in is a test helper
from support.worker_stepped_env import WorkerSteppedEnv

FLOOR = 1.2


class StepClock:
    """A vector env's step_async/step_wait, with the time of every step_async (the training loop's period)."""

    def __init__(self, env) -> None:
        self.env, self.step_async_times, self.steps = env, [], 0
        for name in ("num_envs", "single_observation_space", "single_action_space", "metadata"):
            setattr(self, name, getattr(env, name))

    @property
    def unwrapped(self):
        return self

    def reset(self, **kwargs):
        return self.env.reset(**kwargs)

    def step_async(self, actions) -> None:
        self.step_async_times.append(time.perf_counter())
        self.env.step_async(actions)

    def step_wait(self):
        self.steps += 1
        return self.env.step_wait()

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def get_state(self) -> None:
        return None

    def close(self) -> None:
        self.env.close()


def jsbsim_env(num_envs: int, workers: int) -> StepClock:
    from flightuq.registration import JSBSIM_ID, make_vector_env

    return StepClock(make_vector_env(JSBSIM_ID, num_envs, "paper", workers=workers, workers_on="local"))


def env_step_time(env: StepClock, steps: int = 40) -> float:
    """Mean wall time of the env's step alone (random actions, nothing else running in this process)."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.single_action_space.low, env.single_action_space.high
    env.step(rng.uniform(low, high, (env.num_envs, len(low))).astype(np.float32))  # warm-up
    started = time.perf_counter()
    for _ in range(steps):
        env.step(rng.uniform(low, high, (env.num_envs, len(low))).astype(np.float32))
    elapsed = time.perf_counter() - started
    env.step_async_times, env.steps = [], 0  # the training run's clock starts empty
    return elapsed / steps


def timed_run(
    config: TrainConfig, env_step_s: float, overlap: bool, folder: Path, env=None
) -> dict[str, float]:
    env = env or StepClock(WorkerSteppedEnv(config.num_envs, config.scenario, step_time_s=env_step_s))
    trainer = Trainer(config, folder, env=env, overlap=overlap)
    update_s: list[float] = []
    update = trainer.agent.update

    def timed_update(*args, **kwargs):
        started = time.perf_counter()
        try:
            return update(*args, **kwargs)
        finally:
            update_s.append(time.perf_counter() - started)

    trainer.agent.update = timed_update
    trainer.run()
    # Vector steps after learning starts (and the first 50 of them, warm-up), to the last one.
    first = config.agent.learning_starts // config.num_envs + 50
    starts = np.array(env.step_async_times[first:])
    wall_per_step = float(np.diff(starts).mean())
    # Gradient steps of the measured steps only: those after the first measured step.
    n_updates_measured = round((len(starts) - 1) * config.num_envs * config.agent.updates_per_step)
    learn_per_step = sum(update_s[-n_updates_measured:]) / (len(starts) - 1)
    worst = max(env_step_s, learn_per_step)
    return {"wall": wall_per_step, "learn": learn_per_step, "env": env_step_s, "ratio": wall_per_step / worst}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env-step-ms", type=float, default=None, help="T_env (default: the measured T_learn)"
    )
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=4000, help="env transitions per run")
    parser.add_argument(
        "--jsbsim", type=int, default=None, metavar="W", help="the JSBSim vector env, W workers"
    )
    args = parser.parse_args()
    config = TrainConfig(
        num_envs=args.num_envs,
        total_steps=args.steps,
        checkpoint_interval=10 * args.steps,  # only the final checkpoint, after the measured steps
        log_interval=10 * args.steps,
        progress=False,
        agent=AgentConfig(learning_starts=1000 if args.jsbsim is None else 400),
    )
    with tempfile.TemporaryDirectory() as tmp:
        envs = [None, None]
        if args.jsbsim is not None:
            envs = [jsbsim_env(args.num_envs, args.jsbsim) for _ in range(2)]
            env_step_s = env_step_time(envs[0])
            print(f"JSBSim vector env, {args.jsbsim} local workers: T_env {1e3 * env_step_s:.1f} ms alone")
        elif args.env_step_ms is None:
            probe = timed_run(config, 0.0, False, Path(tmp) / "probe")
            env_step_s = probe["learn"]
        else:
            env_step_s = args.env_step_ms / 1e3
        print(
            f"{args.num_envs} aircraft, {config.agent.updates_per_step} updates/transition "
            f"({args.num_envs * config.agent.updates_per_step:g} gradient steps per env step), "
            f"hidden {list(config.agent.hidden_sizes)}, ensemble {config.agent.ensemble_size}, 1 torch thread"
        )
        for overlap, env in zip((True, False), envs, strict=True):
            r = timed_run(config, env_step_s, overlap, Path(tmp) / f"overlap-{overlap}", env)
            print(
                f"overlap {'on ' if overlap else 'off'}: wall/env step {1e3 * r['wall']:.2f} ms, "
                f"T_env {1e3 * r['env']:.2f} ms, T_learn {1e3 * r['learn']:.2f} ms, "
                f"wall / max(T_env, T_learn) = {r['ratio']:.3f}"
                + (f" (floor <= {FLOOR}: {'ok' if r['ratio'] <= FLOOR else 'MISSED'})" if overlap else "")
            )


if __name__ == "__main__":
    main()
