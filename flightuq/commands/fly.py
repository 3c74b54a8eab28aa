"""`flightuq fly`: fly episodes with a controller on either backend, print the outcomes, record them."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from flightuq.controllers import load_controller
from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID
from flightuq.rollout import EpisodeResult, fly_episode, outcome_rates, outcome_table, to_trace
from flightuq.scenario import DEFAULT_SCENARIO, Scenario, load_scenario

BACKENDS = {"kinematic": KINEMATIC_ID, "jsbsim": JSBSIM_ID}


def add_recording_options(p: argparse.ArgumentParser, *, default: bool) -> None:
    """--record/--no-record, --rerun-connect [URL], --rerun-spawn (shared by every command that records)."""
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


def add_episode_options(p: argparse.ArgumentParser, *, episodes: int) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="bundled name or .toml path (default: paper)")
    p.add_argument(
        "--backend", choices=sorted(BACKENDS), default="kinematic", help="dynamics (default: kinematic)"
    )
    p.add_argument(
        "--controller", default="baseline", help="'baseline' or a training run folder / checkpoint"
    )
    p.add_argument("--episodes", type=int, default=episodes, help=f"episodes to fly (default: {episodes})")
    p.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k (default: 0)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<command>-<time>)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fly", help="fly episodes with a controller, print outcomes, record them")
    add_episode_options(p, episodes=5)
    add_recording_options(p, default=True)
    p.set_defaults(func=run)


def run_folder(out: Path | None, command: str) -> Path:
    folder = out if out is not None else Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def connect_url(args: argparse.Namespace) -> str | None:
    if args.rerun_connect is None:
        return None
    from flightuq.recording import DEFAULT_CONNECT_URL, check_connect_url

    return DEFAULT_CONNECT_URL if args.rerun_connect == "default" else check_connect_url(args.rerun_connect)


def fly_and_record(
    scenario: Scenario, args: argparse.Namespace, folder: Path, *, label: str, recording: str = "episodes.rrd"
) -> list[EpisodeResult]:
    """Fly `args.episodes` episodes and (unless --no-record) record each one as it ends."""
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes}: must be at least 1")
    controller = load_controller(args.controller, scenario)
    env = gym.make(BACKENDS[args.backend], scenario=scenario)
    recorder = None
    if args.record or args.rerun_connect is not None or args.rerun_spawn:
        from flightuq.recording import FlightRecorder

        recorder = FlightRecorder(
            folder / recording if args.record else None,
            recording_id=f"{label}-{folder.name}",
            scenario=scenario,
            connect=connect_url(args),
            spawn=args.rerun_spawn,
        )
    results = []
    try:
        if recorder is not None and (uncertainty := getattr(controller, "uncertainty", None)) is not None:
            log_uncertainty_fields(recorder, controller, uncertainty, scenario)
        for k in range(args.episodes):
            result = fly_episode(env, controller, index=k, seed=args.seed + k)
            results.append(result)
            if recorder is not None:
                recorder.log_episode(k, to_trace(result))
    finally:
        env.close()
        if recorder is not None:
            recorder.close()
    return results


def log_uncertainty_fields(recorder: Any, policy: Any, uncertainty: Any, scenario: Scenario) -> None:
    """The agent's u_e and u_a over the scenario's area, averaged over headings (the paper's heatmaps)."""
    from flightuq.fields import scenario_grid, uncertainty_field

    lat, lon = scenario_grid(scenario)
    field = uncertainty_field(policy, uncertainty, scenario, lat, lon)
    recorder.log_field("u_e", lat, lon, field.u_e)
    recorder.log_field("u_a", lat, lon, field.u_a)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    folder = run_folder(args.out, "fly")
    results = fly_and_record(scenario, args, folder, label="fly")
    print(f"{scenario.name} on {args.backend}, controller {args.controller}\n")
    print(outcome_table(results))
    report = {
        "scenario": scenario.name,
        "backend": args.backend,
        "controller": args.controller,
        **outcome_rates(results),
        "episodes_detail": [r.summary() for r in results],
    }
    atomic_write(folder / "outcomes.json", json.dumps(report, indent=2) + "\n")
    print(
        f"\nrun folder: {folder}"
        + (f"  (open the recording: rerun {folder / 'episodes.rrd'})" if args.record else "")
    )
    return 0
