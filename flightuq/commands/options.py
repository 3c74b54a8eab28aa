"""Argument groups several commands share, and turning them into workflow options."""

from __future__ import annotations

import argparse

from flightuq.commands.types import COUNT, OUT_FOLDER, SEED
from flightuq.registration import BACKENDS
from flightuq.scenario import DEFAULT_SCENARIO
from flightuq.workflows.common import RecordingOptions


def add_recording_options(p: argparse.ArgumentParser, *, default: bool) -> None:
    """--record/--no-record, --rerun-connect [URL], --rerun-spawn (every command that records)."""
    p.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=default,
        help=f"write a Rerun recording (.rrd) into the run folder (default: {'on' if default else 'off'})",
    )
    p.add_argument(
        "--rerun-connect",
        nargs="?",
        const="default",
        default=None,
        metavar="URL",
        help="also stream live to a running Rerun viewer (default URL rerun+http://127.0.0.1:9876/proxy)",
    )
    p.add_argument("--rerun-spawn", action="store_true", help="start a Rerun viewer and stream to it")


def recording_options(args: argparse.Namespace) -> RecordingOptions:
    return RecordingOptions(record=args.record, connect=args.rerun_connect, spawn=args.rerun_spawn)


def add_scenario_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="bundled name or .toml path (default: paper)")


def add_backend_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend", choices=sorted(BACKENDS), default="kinematic", help="dynamics (default: kinematic)"
    )


def add_controller_option(p: argparse.ArgumentParser, default: str = "baseline") -> None:
    p.add_argument(
        "--controller",
        default=default,
        help="'baseline', 'hold-heading' or a training run folder / checkpoint (default: %(default)s)",
    )


def add_episodes_options(p: argparse.ArgumentParser, *, episodes: int, command: str) -> None:
    p.add_argument("--episodes", type=COUNT, default=episodes, help=f"episodes to fly (default: {episodes})")
    add_seed_option(p, 0, "episode k is reset with seed + k")
    p.add_argument(
        "--out", type=OUT_FOLDER, default=None, help=f"run folder (default: runs/{command}-<time>)"
    )


def add_seed_option(p: argparse.ArgumentParser, default: int, what: str) -> None:
    p.add_argument("--seed", type=SEED, default=default, help=f"{what}, >= 0 (default: {default})")
