"""Fast vs fidelity: the same starts on both backends, open and closed loop; Markdown + JSON + recording."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightuq.controllers import load_controller
from flightuq.episodes.compare import EpisodeComparison, markdown_report, timed_comparison
from flightuq.fileio import atomic_write
from flightuq.scenario import DEFAULT_SCENARIO, load_scenario
from flightuq.workflows.common import RecordingOptions, check_episodes, open_recorder, run_folder


@dataclass
class CompareOptions:
    scenario: str = DEFAULT_SCENARIO
    controller: str = "baseline"
    episodes: int = 5
    seed: int = 0
    out: Path | None = None
    recording: RecordingOptions = field(default_factory=RecordingOptions)


def compare(options: CompareOptions, say: Callable[[str], None] = print) -> dict[str, Any]:
    """The comparison report; `compare.md`, `compare.json` (and `compare.rrd`) in the run folder."""
    check_episodes(options.episodes)
    scenario = load_scenario(options.scenario)
    controller = load_controller(options.controller, scenario)
    folder = run_folder(options.out, "compare")
    recorder = open_recorder(
        "compare", options.recording, folder, "compare.rrd", label="compare", scenario=scenario
    )

    def record(c: EpisodeComparison) -> None:
        if recorder is not None:
            recorder.log_comparison(
                c.index,
                {"kinematic": c.kinematic, "jsbsim": c.jsbsim, "jsbsim_open_loop": c.jsbsim_open_loop},
            )

    try:
        _, report = timed_comparison(
            scenario,
            controller,
            label=options.controller,
            episodes=options.episodes,
            seed=options.seed,
            on_episode=record,
        )
    finally:
        if recorder is not None:
            recorder.close()
    text = markdown_report(report)
    atomic_write(folder / "compare.json", json.dumps(report, indent=2) + "\n")
    atomic_write(folder / "compare.md", text)
    say(text)
    say(
        f"run folder: {folder}"
        + (f"  (open the recording: rerun {folder / 'compare.rrd'})" if options.recording.record else "")
    )
    return report
