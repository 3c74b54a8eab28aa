"""The batched monitor's speed, measured in one run: monitored decisions per second at M aircraft against
the single-episode loop, and the monitored batch's cost against the same batch flown by the policy alone.

For each contingency (descend-uncertainty, confident-action), on each scenario (the run's own, where the
monitor is mostly calm, and paper-north, where it engages on about a third of the decisions):
  * single: `fly_episode(env, monitored_controller(...))`, a few episodes one after another;
  * batched: `fly_monitored_batch` over the native kinematic vector env of M aircraft;
  * alone: `fly_alone_batch` of the policy on the same M starts, no uncertainty source (what the monitor adds
    to a batch is its cost).
Every episode is cut at --decisions; each flight is the best of --repeats runs. Times are CPU seconds of
this process (one torch thread; the kinematic env steps in-process), so other work on a shared machine does
not count (wall times are printed beside them, with the load average). Floors: batched >= 20x single per
decision, monitored <= 3x alone.

The networks' arithmetic bounds both ratios: per row the source runs the actor and N critics (one forward
gives the policy's action too), the policy alone only the actor; and each aircraft under descend-uncertainty
adds its 4 x H probe rows (32 at H = 8) a decision. The "rows/dec" column counts the rows the source scored
per decision of the batch, and "of bound" compares the batch's rate with the arithmetic alone (rows/dec x
the source's CPU time per row at 256 rows): where it is near 100 % the batch is as fast as its arithmetic,
and only fewer rows or a faster kernel make it faster.

Without RUN an agent is trained for --steps in a temp folder: the default configuration (the demo's
networks: 5 critics of 2 x 256), or with --tiny the tests' (3 critics of 2 x 32).

    nice .venv/bin/python tools/bench_batched_monitor.py [RUN] [--aircraft 256] [--decisions 200]
    nice .venv/bin/python tools/bench_batched_monitor.py --tiny --steps 600
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import torch

SPEEDUP_FLOOR = 20.0
COST_CEILING = 3.0


def timed(fn, repeats: int):  # type: ignore[no-untyped-def]
    """(result, CPU s, wall s) of fn(), the best of `repeats` runs (each run flies the same episodes)."""
    best = (None, math.inf, math.inf)
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        if cpu < best[1]:
            best = (out, cpu, wall)
    return best


def per_row_s(fn, rows, repeats: int = 5) -> float:  # type: ignore[no-untyped-def]
    """Best CPU seconds per row of fn(rows)."""
    fn(rows)
    best = math.inf
    for _ in range(repeats):
        c0 = time.process_time()
        fn(rows)
        best = min(best, (time.process_time() - c0) / len(rows))
    return best


class CountingSource:
    """The source, counting the rows each call scores (its attributes, `agent` included, passed through)."""

    def __init__(self, source) -> None:  # type: ignore[no-untyped-def]
        self.source, self.rows = source, 0

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self.source, name)

    def __call__(self, obs):  # type: ignore[no-untyped-def]
        self.rows += len(obs)
        return self.source(obs)

    def policy_and_uncertainty(self, obs):  # type: ignore[no-untyped-def]
        self.rows += len(obs)
        return self.source.policy_and_uncertainty(obs)

    def candidates(self, obs, env_actions):  # type: ignore[no-untyped-def]
        self.rows += len(obs)
        return self.source.candidates(obs, env_actions)


def train(steps: int, folder: Path, tiny: bool) -> Path:
    from flightuq.agent.config import AgentConfig, TrainConfig
    from flightuq.agent.train import Trainer

    kind = "the tests' tiny" if tiny else "a default-configuration"
    print(f"training {kind} agent for {steps} steps in {folder} ...", flush=True)
    agent = (
        AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=200)
        if tiny
        else AgentConfig()
    )
    config = TrainConfig(total_steps=steps, checkpoint_interval=steps, progress=False, agent=agent)
    Trainer(config, folder).run()
    return folder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", nargs="?", type=Path, help="a finished run (default: train one)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps without RUN")
    parser.add_argument(
        "--tiny", action="store_true", help="without RUN: the tests' tiny networks (2 x 32, 3 critics)"
    )
    parser.add_argument("--aircraft", type=int, default=256)
    parser.add_argument("--decisions", type=int, default=200, help="decision limit of every episode")
    parser.add_argument("--single-episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs of each flight")
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run = args.run or train(args.steps, Path(tmp) / "agent", args.tiny)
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
    rows = agent.buffer_observations()[: args.aircraft]
    actor_row_s = per_row_s(policy.act, rows)
    source_row_s = per_row_s(source.policy_and_uncertainty, rows)
    print(
        f"per row at {len(rows)} rows: source (actor + critics, one forward) {1e6 * source_row_s:.2f} us, "
        f"policy action (actor) {1e6 * actor_row_s:.2f} us\n"
    )
    print(
        "| scenario | contingency | under contingency | single dec/s | batched dec/s | speedup | alone dec/s "
        "| monitored / alone | rows/dec | of bound | wall: speedup, cost |"
    )
    print("|:--|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
    own = run_scenario(agent, None)
    for base in (own, load_scenario("paper-north")):
        data = base.to_dict()
        data["timing"]["max_decisions"] = args.decisions
        scenario = parse_scenario(data)
        venv = make_vector_env(KINEMATIC_ID, args.aircraft, scenario)
        env = gym.make(KINEMATIC_ID, scenario=scenario)
        for contingency in ("descend-uncertainty", "confident-action"):
            controller = monitored_controller(
                scenario, source, normaliser, policy=policy, contingency=contingency, **monitor
            )
            alone, alone_cpu, alone_wall = timed(
                lambda: fly_alone_batch(venv, scenario, policy, seed=0),  # noqa: B023
                args.repeats,
            )
            single, single_cpu, single_wall = timed(
                lambda: [fly_episode(env, controller, seed=k) for k in range(args.single_episodes)],  # noqa: B023
                args.repeats,
            )
            counting = CountingSource(source)
            batched, batch_cpu, batch_wall = timed(
                lambda: fly_monitored_batch(
                    venv,  # noqa: B023
                    scenario,  # noqa: B023
                    policy=policy,
                    source=counting,  # noqa: B023
                    normaliser=normaliser,
                    gate=BatchMonitor(**monitor),
                    contingency=contingency,  # noqa: B023
                    seed=0,
                ),
                args.repeats,
            )
            n_alone = sum(ep.decisions for ep in alone)
            n_single = sum(ep.decisions for ep in single)
            n_batch = sum(ep.decisions for ep in batched)
            under = (
                sum(ep.decisions - ep.decisions_by_controller().get("policy", 0) for ep in batched) / n_batch
            )
            single_rate, batch_rate, alone_rate = (
                n_single / single_cpu,
                n_batch / batch_cpu,
                n_alone / alone_cpu,
            )
            speedup, cost = batch_rate / single_rate, alone_rate / batch_rate
            rows_per_decision = counting.rows / args.repeats / n_batch
            of_bound = batch_rate * rows_per_decision * source_row_s
            wall_speedup = (n_batch / batch_wall) / (n_single / single_wall)
            wall_cost = (n_alone / alone_wall) / (n_batch / batch_wall)
            print(
                f"| {base.name} | {contingency} | {under:.1%} | {single_rate:.0f} | {batch_rate:.0f} | "
                f"**{speedup:.1f}x** {'ok' if speedup >= SPEEDUP_FLOOR else 'below 20x'} | {alone_rate:.0f} "
                f"| **{cost:.2f}x** {'ok' if cost <= COST_CEILING else 'above 3x'} | "
                f"{rows_per_decision:.1f} | {of_bound:.0%} | "
                f"{wall_speedup:.1f}x, {wall_cost:.2f}x |",
                flush=True,
            )
        env.close()
        venv.close()
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
