"""`flightuq evaluate RUN`: fly episodes with a trained agent and print outcome statistics as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flightuq.commands.fly import add_recording_options
from flightuq.fileio import atomic_write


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
    add_recording_options(p, default=True)
    p.add_argument(
        "--record-episodes",
        type=int,
        default=5,
        help="episodes to record (the first ones, same starts as the evaluation; default 5), into "
        "RUN/evaluate/<backend>-seed<seed>/episodes.rrd",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.agent.evaluate import evaluate_policy
    from flightuq.agent.trained import load_agent
    from flightuq.errors import ConfigError

    if args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1 (got {args.episodes})")
    if args.record and args.record_episodes < 1:
        raise ConfigError(f"--record-episodes: must be >= 1, or --no-record (got {args.record_episodes})")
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
    if args.record or args.rerun_connect is not None or args.rerun_spawn:
        if args.record_episodes < 1:
            raise ConfigError(
                f"--record-episodes {args.record_episodes}: must be at least 1 (or --no-record)"
            )
        result["recording"] = str(_record_episodes(args, scenario))
    text = json.dumps(result, indent=2)
    print(text)
    if args.output is not None:
        atomic_write(args.output, text + "\n")
    return 0


def _record_episodes(args: argparse.Namespace, scenario: str) -> Path:
    """Fly the evaluation's first starts again one by one (sub-env i of the vector env is seeded seed + i,
    as a single env seeded so), recorded with the agent's per-decision uncertainty and its fields."""
    from flightuq.commands.fly import fly_and_record, run_folder
    from flightuq.scenario import load_scenario

    folder = run_folder(args.run / "evaluate" / f"{args.backend}-seed{args.seed}", "evaluate")
    flights = argparse.Namespace(
        **{**vars(args), "controller": str(args.run), "episodes": args.record_episodes}
    )
    fly_and_record(load_scenario(scenario), flights, folder, label="evaluate")
    print(f"recorded {args.record_episodes} episodes: rerun {folder / 'episodes.rrd'}", file=sys.stderr)
    return folder / "episodes.rrd"
