"""Fast vs fidelity: the same starts on both backends, open and closed loop (on a weather scenario also the
still-air kinematic model against JSBSim in the weather); Markdown + JSON + divergence PNG + recording."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from flightuq.episodes.compare import STILL_AIR, EpisodeComparison, markdown_report, timed_comparison
from flightuq.fileio import atomic_write
from flightuq.workflows.common import (
    check_episodes,
    controller_on_scenario,
    open_recorder,
    run_folder,
    viewer_hint,
)
from flightuq.workflows.options import CompareOptions


def compare(options: CompareOptions, say: Callable[[str], None] = print) -> dict[str, Any]:
    """The comparison report; `compare.md`, `compare.json`, `divergence.png` (and `compare.rrd`) in the run
    folder."""
    check_episodes(options.episodes)
    options.recording.check()
    controller, scenario = controller_on_scenario(options.controller, options.scenario)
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
            if c.kinematic_still_air is not None and c.jsbsim_still_air_open_loop is not None:
                # Its own reference: the recorder measures divergence from the first flight it is given.
                recorder.log_comparison(
                    c.index,
                    {
                        STILL_AIR: c.kinematic_still_air,
                        "jsbsim_still_air_open_loop": c.jsbsim_still_air_open_loop,
                    },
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
    from flightuq.figures import plot_divergence  # matplotlib: ~0.4 s, not for a bad option

    text = markdown_report(report)
    atomic_write(folder / "compare.json", json.dumps(report, indent=2) + "\n")
    atomic_write(folder / "compare.md", text)
    plot_divergence(report, folder / "divergence.png")
    say(text)
    say(
        f"run folder: {folder}"
        + (
            f"  (open the recording: {viewer_hint(folder / 'compare.rrd')})"
            if options.recording.record
            else ""
        )
    )
    return report
