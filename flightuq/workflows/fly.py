"""Fly episodes with a controller on either backend: outcome table, `outcomes.json`, a recording."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from flightuq.controllers import Controller
from flightuq.episodes.episode import Episode
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import outcome_table, summarize
from flightuq.fileio import atomic_write
from flightuq.scenario import Scenario
from flightuq.workflows.common import (
    RecordingOptions,
    check_backend,
    check_episodes,
    controller_on_scenario,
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
    """Fly `options.episodes` episodes (reset seeds seed, seed + 1, ...), print the table, write the report.
    A run's policy flies the run's own scenario unless `options.scenario` is given."""
    check_episodes(options.episodes)
    check_backend(options.backend)
    options.recording.check()
    controller, scenario = controller_on_scenario(options.controller, options.scenario)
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
    flown: list[Episode] = []
    try:
        with _episode_recorder(scenario, controller, folder, recording, label, file_name) as recorder:
            for k in range(episodes):
                flown.append(fly_episode(env, controller, index=k, seed=seed + k))
                if recorder is not None:
                    recorder.log_episode(k, flown[-1])
    finally:
        env.close()
    return flown, (folder / file_name if recording.record else None)


def record_flown(
    scenario: Scenario,
    controller: Controller,
    flown: list[Episode],
    folder: Path,
    recording: RecordingOptions,
    label: str,
    file_name: str = "episodes.rrd",
) -> Path | None:
    """Record episodes already flown (an evaluation's batch) as `fly_and_record` records those it flies;
    the `.rrd` path, or None when streaming only."""
    with _episode_recorder(scenario, controller, folder, recording, label, file_name) as recorder:
        if recorder is not None:
            for k, episode in enumerate(flown):
                recorder.log_episode(k, episode)
    return folder / file_name if recording.record else None


@contextmanager
def _episode_recorder(
    scenario: Scenario,
    controller: Controller,
    folder: Path,
    recording: RecordingOptions,
    label: str,
    file_name: str,
) -> Iterator[Any]:
    """The flight recorder the options ask for (None if none), the controller's fields already in it;
    closed on the way out, also on an exception or Ctrl-C."""
    recorder = open_recorder("flight", recording, folder, file_name, label=label, scenario=scenario)
    try:
        if recorder is not None and hasattr(controller, "uncertainty_at"):
            log_uncertainty_fields(recorder, controller, scenario)
        yield recorder
    finally:
        if recorder is not None:
            recorder.close()


def log_uncertainty_fields(recorder: Any, controller: Any, scenario: Scenario) -> None:
    """The controller's u_e and u_a at (s, pi(s)) over the scenario's area, averaged over 8 headings (the
    paper's heatmaps, coarser than the `field` command's)."""
    from flightuq.episodes.fields import policy_field, scenario_grid

    lat, lon = scenario_grid(scenario)
    field_ = policy_field(controller.uncertainty_at, scenario, lat, lon, headings=8)
    recorder.log_field("u_e", lat, lon, field_.u_e)
    recorder.log_field("u_a", lat, lon, field_.u_a)
