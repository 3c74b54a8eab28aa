"""The exploration study: run the sweep of a shipped study config (studies/exploration*.toml), then
measure every run, give the verdicts and write the figures and report.md; or (`report_only`) only the
latter from a finished study folder. Every number in the report is computed from the run folders here.

Study folder (default runs/explore-<scale>): the sweep's own files (sweep.toml, plan.json, runs/, summary.json)
and, beside them (or in --out with report_only):
    report.md   measures.json (every run's measures)   verdicts.json (cells, distances, overall)
    exploration-success.png   exploration-coverage.png   exploration-steps.png
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.workflows.options import EXPLORE_SCALES, ExploreOptions

if TYPE_CHECKING:  # the study's modules load numpy, matplotlib and the envs; the command line imports this
    pass

RANDOM_EPISODES = 200  # random-policy reach per rung in the report (tools/random_reach.py's default)
FIGURES = {
    "success": "exploration-success.png",
    "coverage": "exploration-coverage.png",
    "steps": "exploration-steps.png",
}


@dataclass
class ExploreResult:
    report: Path
    failed: list[str]


def study_config(scale: str) -> Path:
    from flightuq.workflows.sweep import shipped_or_file

    return shipped_or_file(scale, EXPLORE_SCALES)


def explore(options: ExploreOptions, say: Callable[[str], None] = print) -> ExploreResult:
    """Sweep (unless report_only), then measure and report."""
    from flightuq.workflows.sweep import report_source, sweep_study

    if options.report_only is not None:
        source = report_source(options.report_only)
        check_ladder(source)
        return ExploreResult(build_report(source, options.out or source, say), [])
    from flightuq.study.grid import load_plan
    from flightuq.study.seed_axis import seed_settings, seeded_config

    config = study_config(options.scale)
    plan = load_plan(config)  # a bad config fails here, before anything is written
    seed_settings(plan.study, config)
    folder = (
        options.out
        or Path("runs") / f"explore-{options.scale if options.scale in EXPLORE_SCALES else plan.name}"
    )
    config = seeded_config(config, options.seeds, folder)
    result = sweep_study(config, folder, options, say)
    return ExploreResult(build_report(folder, folder, say), result.failed)


def check_ladder(source: Path) -> None:
    """ConfigError unless the runs under `source` are an exploration study's: sparse tasks (no heading
    shaping) with evaluations during training, which every measure of the report is made of."""
    from flightuq.study.data import load_runs

    for run in load_runs(source):
        heading = (run.scenario or {}).get("reward", {}).get("heading_weight")
        interval = run.config.get("eval_interval", 0)
        if heading != 0 or not interval:
            why = "no scenario record" if run.scenario is None else f"heading_weight = {heading}"
            raise ConfigError(
                f"--report-only {source}: {run.key} is not an exploration study run ({why}, evaluations "
                f"every {interval} steps); allowed: a folder of `flightuq explore` runs (sparse rewards, "
                "heading_weight = 0, with eval_interval > 0). For a paper study use `flightuq reproduce "
                "--report-only`"
            )


def build_report(source: Path, out: Path, say: Callable[[str], None] = print) -> Path:
    """Measures, verdicts, figures and report.md of the run folders under `source`, into `out`."""
    from flightuq.study import exploration_figures as figures
    from flightuq.study.data import load_runs
    from flightuq.study.exploration import measure_run, read_observations, study_verdicts
    from flightuq.study.exploration_coverage import coverage_maps
    from flightuq.study.exploration_report import render_report, study_text, verdicts_json
    from flightuq.study.random_reach import random_reach

    runs = load_runs(source)
    runs = [r for r in runs if r.scenario is not None]
    if not runs:
        raise ConfigError(f"{source}: no run folders (with config.json, metrics.jsonl, scenario.json) in it")
    out.mkdir(parents=True, exist_ok=True)
    # each buffer read once: the measures' coverage and the coverage maps both come from it
    observations = {r.key: None if r.folder is None else read_observations(r.folder) for r in runs}
    measures = sorted(
        (measure_run(r, observations[r.key]) for r in runs),
        key=lambda m: (m.distance_deg, m.rule, m.lambda_e, m.seed),
    )
    verdicts = study_verdicts(measures)
    maps = coverage_maps(measures, verdicts, observations, {r.key: r.scenario for r in runs})
    drawn = {
        "success": figures.success_figure(measures, out / FIGURES["success"]).path,
        "coverage": figures.coverage_figure(maps, out / FIGURES["coverage"]).path,
        "steps": figures.steps_figure(measures, out / FIGURES["steps"]).path,
    }
    scenarios = {m.distance_deg: m.scenario for m in measures}
    reach = {d: random_reach(name, RANDOM_EPISODES, seed=0) for d, name in sorted(scenarios.items())}
    title, description, statuses = study_text(source)
    atomic_write(out / "measures.json", json.dumps([asdict(m) for m in measures], indent=2))
    atomic_write(out / "verdicts.json", json.dumps(verdicts_json(verdicts), indent=2))
    text = render_report(title, description, source, measures, verdicts, maps, reach, drawn, out, statuses)
    atomic_write(out / "report.md", text)
    by_distance = ", ".join(f"{d:g}°: {v}" for d, v in verdicts.by_distance.items())
    say(f"report in {out / 'report.md'} (claim {verdicts.overall}; {by_distance or 'no cells'})")
    return out / "report.md"
