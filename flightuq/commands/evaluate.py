"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="evaluate a trained agent",
        description="Fly episodes with a trained run's deterministic policy; prints success rate, detection "
        "rate, mean return, mean closest approach to a detector and mean u_e / u_a per decision as JSON.",
    )
    p.add_argument("run", type=Path, help="run folder written by `flightuq train`")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--backend", default="kinematic", help="kinematic (default) or jsbsim")
    p.add_argument("--scenario", default=None, help="scenario to fly (default: the run's own)")
    p.add_argument("--seed", type=int, default=12345, help="seed of the start conditions")
    p.add_argument("--output", type=Path, default=None, help="also write the JSON to this file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.agent.checkpoint import atomic_write_text
    from flightuq.agent.evaluate import evaluate_policy
    from flightuq.agent.trained import load_agent
    from flightuq.errors import ConfigError

    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1 (got {args.episodes})")
    if args.backend not in ("kinematic", "jsbsim"):
        raise ConfigError(f"--backend: must be one of kinematic, jsbsim (got {args.backend!r})")
    if not args.run.is_dir():
        raise ConfigError(f"{args.run}: no such run folder")
    agent = load_agent(args.run)
    scenario = args.scenario or agent.config.scenario
    if args.scenario is not None:
        from flightuq.scenario import load_scenario

        load_scenario(scenario)  # a bad name fails here with one line
    env_id = agent.config.env_id
    if args.backend == "jsbsim" and not env_id.startswith("flightuq/"):
        raise ConfigError(f"--backend jsbsim: the run was trained on {env_id}, not a flightuq task")
    result = evaluate_policy(
        agent.act,
        env_id,
        scenario,
        args.episodes,
        seed=args.seed,
        backend="jsbsim" if args.backend == "jsbsim" else "vector",
        uncertainty=agent.uncertainty,
    )
    result = {
        "run": str(args.run),
        "step": agent.step,
        "scenario": scenario,
        "backend": args.backend,
        **result,
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.output is not None:
        atomic_write_text(args.output, text + "\n")
    return 0
