"""`flightuq demo`: the main job on the default scenario (see `flightuq.workflows.demo`)."""

from __future__ import annotations

import argparse

from flightuq.commands import options
from flightuq.commands.types import COUNT, Integer, Number
from flightuq.workflows.demo import DemoOptions

HELP = "the main job: train, evaluate and fly an agent on the default scenario"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help=HELP)
    options.add_scenario_option(p)
    options.add_controller_option(p, default="train")
    options.add_episodes_options(p, episodes=3, command="demo")
    options.add_recording_options(p, default=True)
    p.add_argument(
        "--steps", type=Integer(1), default=DemoOptions.steps, help="training steps (default: %(default)s)"
    )
    p.add_argument(
        "--lambda-e",
        type=Number(0.0),
        default=DemoOptions.lambda_e,
        help="initial epistemic bonus weight (default: %(default)s)",
    )
    p.add_argument(
        "--eval-episodes",
        type=COUNT,
        default=DemoOptions.eval_episodes,
        help="evaluation episodes (default: %(default)s)",
    )
    p.add_argument(
        "--jsbsim",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also fly one recorded episode on JSBSim (default: on)",
    )
    p.add_argument(
        "--deploy",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also deploy the agent behind its uncertainty monitor on paper-north (default: on)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.workflows.demo import demo

    demo(
        DemoOptions(
            scenario=args.scenario,
            controller=args.controller,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            steps=args.steps,
            lambda_e=args.lambda_e,
            eval_episodes=args.eval_episodes,
            jsbsim=args.jsbsim,
            deploy_scenario=DemoOptions.deploy_scenario if args.deploy else None,
            recording=options.recording_options(args),
        )
    )
    return 0
