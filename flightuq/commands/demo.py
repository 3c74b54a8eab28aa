"""`flightuq demo`: the main job on the default scenario, end to end in a few minutes on 2 cores.

1. train a small uncertainty-aware agent (ensemble distributional SAC, λ_e annealed) on the kinematic model;
2. evaluate it over 100 episodes with random start headings (success / detection rates, mean u_e, u_a);
3. fly a few episodes with it on the kinematic model and one on JSBSim, recorded for Rerun with the critics'
   u_e and u_a at every decision.

`--controller RUN` skips training and uses a run trained earlier; `--controller baseline` flies the built-in
baseline instead.
"""

from __future__ import annotations

import argparse
import json
from argparse import Namespace

from flightuq.commands import fly
from flightuq.rollout import outcome_table
from flightuq.scenario import load_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job: train, evaluate and fly an agent on the default scenario")
    fly.add_episode_options(p, episodes=3)
    fly.add_recording_options(p, default=True)
    p.add_argument("--steps", type=int, default=40_000, help="training steps (default 40000, ~3 min)")
    p.add_argument(
        "--lambda-e", type=float, default=1e-3, help="initial epistemic bonus weight (default 1e-3)"
    )
    p.add_argument("--eval-episodes", type=int, default=100, help="evaluation episodes (default 100)")
    p.add_argument(
        "--jsbsim",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also fly one recorded episode on JSBSim (default: on)",
    )
    p.set_defaults(func=run, backend="kinematic", controller="train")


def run(args: Namespace) -> int:
    scenario = load_scenario(args.scenario)
    folder = fly.run_folder(args.out, "demo")
    trained = args.controller == "train"
    if trained:
        args.controller = str(_train_and_evaluate(args, folder))
    else:
        print(f"flying {args.controller} (no training)")
    print(f"\n{'[3/3] ' if trained else ''}{args.episodes} recorded episodes on the kinematic model\n")
    results = fly.fly_and_record(scenario, args, folder, label="demo")
    print(outcome_table(results))
    recordings = [folder / "episodes.rrd"]
    if args.jsbsim:
        print("\nand one on JSBSim (c172p flight dynamics with flightuq's autopilot)\n")
        jsb = Namespace(**{**vars(args), "backend": "jsbsim", "episodes": 1})
        print(
            outcome_table(
                fly.fly_and_record(
                    scenario, jsb, folder, label="demo-jsbsim", recording="episodes-jsbsim.rrd"
                )
            )
        )
        recordings.append(folder / "episodes-jsbsim.rrd")
    print(f"\nrun folder: {folder}")
    if args.record:
        print("open the recordings: " + "  ".join(f".venv/bin/rerun {p}" for p in recordings))
    return 0


def _train_and_evaluate(args: Namespace, folder):  # -> Path of the trained run
    from flightuq.agent import AgentConfig, TrainConfig, load_agent
    from flightuq.agent.evaluate import evaluate_policy
    from flightuq.agent.train import train
    from flightuq.fileio import atomic_write

    run_dir = folder / "agent"
    config = TrainConfig(
        scenario=args.scenario,
        total_steps=args.steps,
        agent=AgentConfig(seed=args.seed, lambda_e=args.lambda_e),
    )
    config.validate()
    print(
        f"[1/3] training the ensemble distributional SAC agent for {args.steps} steps "
        f"(λ_e = {args.lambda_e:g}, annealed) -> {run_dir}\n"
    )
    train(config, run_dir)
    agent = load_agent(run_dir)
    print(f"\n[2/3] evaluating over {args.eval_episodes} episodes with random start headings\n")
    result = evaluate_policy(
        agent.act,
        config.env_id,
        args.scenario,
        args.eval_episodes,
        seed=10_000 + args.seed,
        uncertainty=agent.uncertainty,
    )
    atomic_write(folder / "evaluation.json", json.dumps(result, indent=2) + "\n")
    keys = (
        "success_rate",
        "detection_rate",
        "truncation_rate",
        "mean_return",
        "mean_closest_approach_m",
        "mean_u_e",
        "mean_u_a",
    )
    print("\n".join(f"  {k:24s} {result[k]:.4g}" for k in keys if k in result))
    return run_dir
