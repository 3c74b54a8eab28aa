"""The safety study (docs/safety.md): train the agents through the sweep of a shipped study config
(studies/safety*.toml), fly every (agent, shift, arm) on paired starts, then measure, give the verdicts and
write the report; or (`report_only`) only the latter from a finished study folder.

Study folder (default runs/safety-<scale>): the sweep's files (sweep.toml, plan.json, runs/, summary.json),
    cells/<agent>/<shift>/<arm>.json (+ .npz)   one per (agent, shift, arm); a cell present is not flown again
    report.md   safety.json   failure-differences.png   risk-coverage-<shift>.png   auroc.png   pairs.rrd
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from flightuq.errors import ConfigError
from flightuq.run_files import MODEL_FILE
from flightuq.workflows.options import SAFETY_SCALES, SafetyOptions

if TYPE_CHECKING:
    from flightuq.study.safety.design import SafetyDesign


@dataclass
class SafetyResult:
    folder: Path
    report: Path
    failed: list[str] = field(default_factory=list)  # runs that did not train, jobs that did not fly
    wall_s: float = 0.0


def study_config(scale: str) -> Path:
    from flightuq.workflows.sweep import shipped_or_file

    return shipped_or_file(scale, SAFETY_SCALES)


def check_shifts(names: tuple[str, ...] | None, design: SafetyDesign) -> tuple[str, ...]:
    """The shifts to fly: all of the design's, or `names`, each one of them (one line naming the first not)."""
    if names is None:
        return design.names
    from flightuq.study.safety.design import check_shift

    return tuple(check_shift(n, design, "--shifts").name for n in names)


def safety(options: SafetyOptions, say: Callable[[str], None] = print) -> SafetyResult:
    """Train (sweep), fly, report (module docstring)."""
    from flightuq.study.grid import load_plan
    from flightuq.study.safety.design import CALIBRATION, load_design
    from flightuq.study.safety.jobs import plan_jobs, run_jobs
    from flightuq.workflows.sweep import report_source, sweep_study

    t0 = time.perf_counter()
    if options.report_only is not None:
        source = report_source(options.report_only)
        report = build_report(source, options.out or source, say)
        return SafetyResult(source, report, wall_s=time.perf_counter() - t0)
    config = study_config(options.scale)
    plan = load_plan(config)  # a bad config fails here, before anything is written
    design = load_design(config)
    shifts = check_shifts(options.shifts, design)
    if options.workers is not None and options.workers < 1:
        raise ConfigError(f"--workers {options.workers}: must be at least 1")
    folder = (
        options.out
        or Path("runs") / f"safety-{options.scale if options.scale in SAFETY_SCALES else plan.name}"
    )
    _check_flown_design(design, folder)
    say(f"[1/4] training {len(plan.runs)} agent(s) ({plan.name}) -> {folder / 'runs'}")
    swept = sweep_study(config, folder, options, say)
    failed = [f"run {key}: did not train" for key in swept.failed]
    agents = {
        spec.key: folder / "runs" / spec.key
        for spec in plan.runs
        if (folder / "runs" / spec.key / MODEL_FILE).is_file()
    }
    if not agents:
        raise ConfigError(f"{folder}: no agent finished training; nothing to fly")
    from flightuq.cores import usable_cores

    workers = options.workers or usable_cores()
    say(f"[2/4] calibration flights ({design.calibration_episodes} per agent, held out)")
    failed += run_jobs(
        plan_jobs(design, folder, agents, shifts, CALIBRATION),
        config=config,
        folder=folder,
        runs_on=options.runs_on,
        workers=workers,
        address=options.address,
        say=say,
    )
    calibrated = {a: r for a, r in agents.items() if _calibrated(folder, a)}
    say(f"[3/4] flying {len(shifts)} shift(s) x {len(design.arms)} arm(s) x {len(calibrated)} agent(s)")
    failed += run_jobs(
        plan_jobs(design, folder, calibrated, shifts, "shifts"),
        config=config,
        folder=folder,
        runs_on=options.runs_on,
        workers=workers,
        address=options.address,
        say=say,
    )
    for line in failed:
        say(f"failed: {line}")
    say("[4/4] report")
    if options.recording.wanted:
        from flightuq.study.safety.recording import record_pairs

        recorded = record_pairs(design, folder, calibrated, options.recording)
        if recorded is not None:
            say(f"representative pairs recorded: {recorded}")
    report = build_report(folder, folder, say)
    return SafetyResult(folder, report, failed, time.perf_counter() - t0)


DESIGN_FILE = "safety-design.json"


def _check_flown_design(design: SafetyDesign, folder: Path) -> None:
    """ConfigError, before anything is written, when the cells in `folder` were flown by another design
    (other starts, arms or shifts would be read as this one's); else the design is recorded there."""
    import json

    from flightuq.fileio import atomic_write, read_json
    from flightuq.study.safety.report import flown_design

    now = flown_design(design)
    path = folder / DESIGN_FILE
    if path.is_file():
        before = read_json(path)
        changed = sorted(k for k in set(now) | set(before) if now.get(k) != before.get(k))
        if changed:
            raise ConfigError(
                f"{design.source}: changed since the cells in {folder} were flown ({', '.join(changed)}); give a "
                "new --out, or delete the cells it no longer describes"
            )
        return
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(now, indent=1))


def _calibrated(folder: Path, agent: str) -> bool:
    from flightuq.study.safety.cells import has_cell
    from flightuq.study.safety.design import CALIBRATION, POLICY

    return has_cell(folder, agent, CALIBRATION, POLICY)


def build_report(source: Path, out: Path, say: Callable[[str], None] = print) -> Path:
    """report.md, safety.json and the figures from the cells in `source`, into `out`."""
    import json

    from flightuq.fileio import atomic_write
    from flightuq.study.safety import figures
    from flightuq.study.safety.cells import read_cells
    from flightuq.study.safety.design import load_design
    from flightuq.study.safety.measures import study_measures
    from flightuq.study.safety.report import render, safety_json

    config = source / "sweep.toml"
    if not config.is_file():
        raise ConfigError(f"{source}: no sweep.toml (not a safety study folder)")
    design = load_design(config)
    cells = read_cells(source)
    if not any(c.shift != "calibration" for c in cells):
        raise ConfigError(f"{source}: no flown cells (cells/<agent>/<shift>/<arm>.json) in it")
    out.mkdir(parents=True, exist_ok=True)
    measures = study_measures(design, cells)
    drawn = figures.draw_all(design, measures, out)
    from flightuq.study.safety.recording import RECORDING_FILE

    recording = next((f / RECORDING_FILE for f in (out, source) if (f / RECORDING_FILE).is_file()), None)
    atomic_write(out / "safety.json", json.dumps(safety_json(design, measures, cells), indent=1))
    from flightuq.fileio import read_toml

    name = read_toml(config).get("sweep", {}).get("name", source.resolve().name)
    atomic_write(out / "report.md", render(design, measures, drawn, recording, source, name))
    say(f"report in {out / 'report.md'}")
    for name, shift in measures["shifts"].items():
        say(f"  {name}: {shift['takeaway']}")
    return out / "report.md"
