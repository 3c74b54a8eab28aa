"""The batched monitor's speed, measured in one run: monitored decisions per second at M aircraft against
the single-episode loop, and the monitored batch's cost against the same batch flown by the policy alone.

For each contingency (descend-uncertainty, confident-action), on each scenario (the run's own, where the
monitor is mostly calm, and paper-north, where it engages on about a third of the decisions):
  * single: `fly_episode(env, monitored_controller(...))`, a few episodes one after another;
  * batched: `fly_monitored_batch` over the native kinematic vector env of M aircraft;
  * alone: `fly_alone_batch` of the policy on the same M starts, no uncertainty source (what the monitor adds
    to a batch is its cost).
Every episode is cut at --decisions. Times are CPU seconds of this process (one torch thread; the
kinematic env steps in-process), so other work on a shared machine does not count; wall times are printed
beside them with the load average. Floors: batched >= 20x single per decision, monitored <= 3x alone.

Without RUN a default-configuration agent (the demo's networks) is trained for --steps in a temp folder.

    nice .venv/bin/python tools/bench_batched_monitor.py [RUN] [--aircraft 256] [--decisions 200]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch

SPEEDUP_FLOOR = 20.0
COST_CEILING = 3.0


def timed(fn):  # type: ignore[no-untyped-def]
    """(result, CPU s, wall s) of fn()."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def train(steps: int, folder: Path) -> Path:
    from flightuq.agent.config import TrainConfig
    from flightuq.agent.train import Trainer

    print(f"training a default-configuration agent for {steps} steps in {folder} ...", flush=True)
    Trainer(TrainConfig(total_steps=steps, checkpoint_interval=steps, progress=False), folder).run()
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", nargs="?", type=Path, help="a finished run (default: train one)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps without RUN")
    parser.add_argument("--aircraft", type=int, default=256)
    parser.add_argument("--decisions", type=int, default=200, help="decision limit of every episode")
    parser.add_argument("--single-episodes", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run = args.run or train(args.steps, Path(tmp) / "agent")
        bench(run, args)


def bench(run: Path, args: argparse.Namespace) -> None:
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.deployment import (
        BatchMonitor,
        Normaliser,
        buffer_stats,
        fly_alone_batch,
        fly_monitored_batch,
        monitored_controller,
    )
    from flightuq.deployment.sources import AgentSource
    from flightuq.episodes.loop import fly_episode
    from flightuq.registration import KINEMATIC_ID, make_vector_env
    from flightuq.scenario import load_scenario, parse_scenario
    from flightuq.workflows.common import run_scenario

    agent = load_agent(run)
    source, policy = AgentSource(agent), AgentController(agent)
    u_e, u_a = source(agent.buffer_observations())
    normaliser = Normaliser.from_params("z", buffer_stats(u_e), buffer_stats(u_a))
    monitor = {"channel": "both", "engage": 1.0, "release": 0.5, "dwell": 3}  # deploy's defaults
    print(
        f"agent {run} (step {agent.step}, hidden {agent.config.agent.hidden_sizes}, "
        f"{agent.config.agent.ensemble_size} critics); M = {args.aircraft}, episodes cut at {args.decisions} "
        f"decisions; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n"
    )
    print(
        "| scenario | contingency | under contingency | single dec/s | batched dec/s | speedup | alone dec/s "
        "| monitored / alone | (wall: speedup, cost) |"
    )
    print("|:--|:--|--:|--:|--:|--:|--:|--:|--:|")
    own = run_scenario(agent, None)
    for base in (own, load_scenario("paper-north")):
        data = base.to_dict()
        data["timing"]["max_decisions"] = args.decisions
        scenario = parse_scenario(data)
        venv = make_vector_env(KINEMATIC_ID, args.aircraft, scenario)
        alone, alone_cpu, alone_wall = timed(lambda: fly_alone_batch(venv, scenario, policy, seed=0))
        alone_decisions = sum(ep.decisions for ep in alone)
        for contingency in ("descend-uncertainty", "confident-action"):
            controller = monitored_controller(
                scenario, source, normaliser, policy=policy, contingency=contingency, **monitor
            )
            env = gym.make(KINEMATIC_ID, scenario=scenario)
            single, single_cpu, single_wall = timed(
                lambda: [fly_episode(env, controller, seed=k) for k in range(args.single_episodes)]  # noqa: B023
            )
            env.close()
            batched, batch_cpu, batch_wall = timed(
                lambda: fly_monitored_batch(
                    venv,
                    scenario,
                    policy=policy,
                    source=source,
                    normaliser=normaliser,
                    gate=BatchMonitor(**monitor),
                    contingency=contingency,  # noqa: B023
                    seed=0,
                )
            )
            n_single = sum(ep.decisions for ep in single)
            n_batch = sum(ep.decisions for ep in batched)
            under = (
                sum(ep.decisions - ep.decisions_by_controller().get("policy", 0) for ep in batched) / n_batch
            )
            rate = {
                "single": n_single / single_cpu,
                "batch": n_batch / batch_cpu,
                "alone": alone_decisions / alone_cpu,
            }
            speedup, cost = rate["batch"] / rate["single"], rate["alone"] / rate["batch"]
            wall_speedup = (n_batch / batch_wall) / (n_single / single_wall)
            wall_cost = (alone_decisions / alone_wall) / (n_batch / batch_wall)
            print(
                f"| {base.name} | {contingency} | {under:.1%} | {rate['single']:.0f} | {rate['batch']:.0f} | "
                f"**{speedup:.1f}x** {'ok' if speedup >= SPEEDUP_FLOOR else 'BELOW 20x'} | {rate['alone']:.0f} "
                f"| **{cost:.2f}x** {'ok' if cost <= COST_CEILING else 'ABOVE 3x'} | {wall_speedup:.1f}x, "
                f"{wall_cost:.2f}x |",
                flush=True,
            )
        venv.close()
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
