"""`flightuq demo`: the main job on the default scenario — fly it with the baseline controller and record it."""

from __future__ import annotations

import argparse

from flightuq.commands import fly


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job: fly the default scenario, print outcomes, record them")
    fly.add_episode_options(p, episodes=5)
    fly.add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = fly.run_folder(None, "demo")
    return fly.run(args)
