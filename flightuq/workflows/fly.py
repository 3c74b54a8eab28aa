"""Fly episodes with a controller on either backend: outcome table, `outcomes.json`, a recording."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from flightuq.controllers import Controller, load_controller
from flightuq.episodes.episode import Episode
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import outcome_table, summarize
from flightuq.fileio import atomic_write
from flightuq.scenario import Scenario, load_scenario
from flightuq.workflows.common import (
    RecordingOptions,
    check_backend,
    check_episodes,
    open_recorder,
    run_folder,
    viewer_hint,
)
from flightuq.workflows.options import FlyOptions


@dataclass
class Flights:
    """What a `fly` run produced."""

    folder: Path
    episodes: list[Episode]
    report: dict[str, Any]
    recording: Path | None


def fly(options: FlyOptions, say: Callable[[str], None] = print) -> Flights:
    """Fly `options.episodes` episodes (reset seeds seed, seed + 1, ...), print the table, write the report."""
    scenario = load_scenario(options.scenario)
    check_episodes(options.episodes)
    check_backend(options.backend)
    controller = load_controller(options.controller, scenario)
    folder = run_folder(options.out, "fly")
    episodes, recording = fly_and_record(
        scenario,
        controller,
        options.backend,
        options.episodes,
        options.seed,
        folder,
        options.recording,
        "fly",
    )
    say(f"{scenario.name} on {options.backend}, controller {options.controller}\n")
    say(outcome_table(episodes))
    report = {
        "scenario": scenario.name,
        "backend": options.backend,
        "controller": options.controller,
        **summarize(episodes),
        "episodes_detail": [e.summary() for e in episodes],
    }
    atomic_write(folder / "outcomes.json", json.dumps(report, indent=2) + "\n")
    say(
        f"\nrun folder: {folder}" + (f"  (open the recording: {viewer_hint(recording)})" if recording else "")
    )
    return Flights(folder, episodes, report, recording)


def fly_and_record(
    scenario: Scenario,
    controller: Controller,
    backend: str,
    episodes: int,
    seed: int,
    folder: Path,
    recording: RecordingOptions,
    label: str,
    file_name: str = "episodes.rrd",
) -> tuple[list[Episode], Path | None]:
    """Fly the episodes one by one, each recorded as it ends (with the controller's uncertainty fields)."""
    env = gym.make(check_backend(backend), scenario=scenario)
    recorder = open_recorder("flight", recording, folder, file_name, label=label, scenario=scenario)
    flown = []
    try:
        if recorder is not None and hasattr(controller, "uncertainty_at"):
            log_uncertainty_fields(recorder, controller, scenario)
        for k in range(episodes):
            flown.append(fly_episode(env, controller, index=k, seed=seed + k))
            if recorder is not None:
                recorder.log_episode(k, flown[-1])
    finally:
        env.close()
        if recorder is not None:
            recorder.close()
    return flown, (folder / file_name if recording.record else None)


def log_uncertainty_fields(recorder: Any, controller: Any, scenario: Scenario) -> None:
    """The controller's u_e and u_a over the scenario's area, averaged over headings (the paper's heatmaps)."""
    from flightuq.episodes.fields import scenario_grid, uncertainty_field

    lat, lon = scenario_grid(scenario)
    field_ = uncertainty_field(controller.act, controller.uncertainty, scenario, lat, lon)
    recorder.log_field("u_e", lat, lon, field_.u_e)
    recorder.log_field("u_a", lat, lon, field_.u_a)
