"""Reproduce the paper's study: run the sweep of a shipped study config (studies/<scale>.toml), then build
the figures, the recording and report.md from its runs; or (`report_only`) only the latter from any
finished sweep folder or folder of run folders.

The sweep folder also keeps study.toml: the study config with its seed axis set (`flightuq.study.seed_axis`).
Report folder (default <sweep folder>/report):
    figure-1.png  figure-2.png  figure-3.png  figure-extended.png (where extended runs logged)
    report.md   verdicts.json
    study.rrd (+ study-deployment.rrd, the same recording id)        deploy/ (finding 6's flights)
    cache/        fields computed from checkpoints, final evaluations (reused by the next report)
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flightuq.errors import ConfigError, FlightUQError
from flightuq.fileio import atomic_write, read_toml
from flightuq.run_files import MODEL_FILE
from flightuq.workflows.options import STUDY_SCALES, ReproduceOptions

if TYPE_CHECKING:  # the study's modules load torch; the command line imports this module
    from flightuq.study.data import FieldSnapshot, RunData, StudyData
    from flightuq.study.settings import StudySettings
    from flightuq.study.verdicts import Verdict

AGENT_3 = 1e-3  # the agent the paper deploys and maps (Figures 2 and 3)


def study_config(scale: str) -> Path:
    from flightuq.workflows.sweep import shipped_or_file

    return shipped_or_file(scale, {s: s for s in STUDY_SCALES})


def reproduce(options: ReproduceOptions, say: Callable[[str], None] = print) -> Path:
    """Sweep (unless report_only) and report; returns report.md's path."""
    from flightuq.study.grid import load_plan
    from flightuq.study.settings import StudySettings
    from flightuq.workflows.sweep import report_source, sweep_study

    if options.report_only is not None:
        source = report_source(options.report_only)
        settings, title = _stored_settings(source)
        return build_report(source, options.out or source / "report", settings, title, options, say)
    from flightuq.study.seed_axis import seeded_config

    config = study_config(options.scale)
    plan = load_plan(config)  # a bad config fails here, before anything is written
    StudySettings.from_table(plan.study, config)
    folder = options.out or Path("runs") / f"study-{plan.name}"
    config = seeded_config(config, options.seeds, folder)
    plan = load_plan(config)
    settings = StudySettings.from_table(plan.study, config)
    sweep_study(config, folder, options, say)
    return build_report(folder, folder / "report", settings, f"Study report: {plan.name}", options, say)


def build_report(
    source: Path,
    out: Path,
    settings: StudySettings,
    title: str,
    options: ReproduceOptions,
    say: Callable[[str], None],
) -> Path:
    from flightuq.cores import usable_cores
    from flightuq.study import extended
    from flightuq.study.data import StudyData, load_runs
    from flightuq.study.field_snapshots import fill_fields
    from flightuq.study.final_flights import final_evaluations
    from flightuq.study.findings import all_findings
    from flightuq.study.report import ReportInputs, render

    runs = load_runs(source)
    if not runs:
        raise ConfigError(f"{source}: no run folders (folders with config.json and metrics.jsonl) in it")
    out.mkdir(parents=True, exist_ok=True)
    study = StudyData(runs, settings.field_steps)
    notes: list[str] = []
    cache = out / "cache"
    for run in study.main:
        missing = fill_fields(run, settings.field_steps, cache / "fields" / _safe(run.key), say)
        if missing:
            notes.append(f"{run.key}: no field snapshot or kept checkpoint near step(s) {missing}")
    main_keys = {r.key for r in study.main}
    final_evaluations(
        study.runs,
        {r.key for r in study.runs} if settings.jsbsim_runs == "all" else main_keys,
        cache / "evaluations",
        episodes=settings.eval_episodes,
        jsbsim_episodes=settings.jsbsim_episodes,
        seed=settings.eval_seed,
        workers=options.workers or usable_cores(),
        say=say,
        also_from=source / "report" / "cache" / "evaluations",  # --report-only into another --out
    )
    deployments, deploy_note = (
        _deploy(study, settings, out / "deploy") if options.deploy else ({}, "deployment not asked for")
    )
    verdicts = all_findings(study, {s: d["episodes"] for s, d in deployments.items()}, deploy_note)
    rows = extended.grid_rows(study)

    outputs = _draw(study, deployments, out, cache, notes, say)
    if deploy_note:
        notes.append(f"finding 6: {deploy_note}")
    report = render(ReportInputs(title, source, study, verdicts, rows, outputs, notes, settings.description))
    atomic_write(out / "report.md", report)
    atomic_write(out / "verdicts.json", json.dumps([_plain(v) for v in verdicts], indent=2))
    summary = ", ".join(f"{v.finding}: {v.status}" for v in verdicts)
    say(f"report in {out / 'report.md'} (findings {summary})")
    return out / "report.md"


def _draw(
    study: StudyData,
    deployments: dict[int, dict[str, Any]],
    out: Path,
    cache: Path,
    notes: list[str],
    say: Callable[[str], None],
) -> dict[str, Path]:
    """Figures 1-3, the extended grid's figure and the recording; what was not made goes to `notes`."""
    from flightuq.study import figures
    from flightuq.study.study_recording import record_study

    outputs = {
        "Figure 1": figures.figure_1(study, out / "figure-1.png").path,
        "Figure 3": figures.figure_3(study, out / "figure-3.png").path,
    }
    shown = _figure_2_source(study, deployments, cache, say)
    snap, episodes = None, []
    if shown is not None:
        snap, run, episodes, caption = shown
        outputs["Figure 2"] = figures.figure_2(snap, run, episodes, out / "figure-2.png", caption).path
    else:
        notes.append("Figure 2 not drawn: no Agent-3 run")
    extended_runs = study.lambda_one + study.extended
    stale = out / "figure-extended.png"
    if figures.has_series(extended_runs):
        outputs["Extended grid"] = figures.figure_extended(extended_runs, stale).path
    else:  # empty axes say nothing: no figure, and an earlier report's is not left to stand for this one
        stale.unlink(missing_ok=True)
        notes.append("Extended grid figure not drawn: no run outside the paper's four agents logged u_e or Q")
    files, why = record_study(
        study, out, f"study-{out.resolve().parent.name}", aleatoric=snap, episodes=episodes
    )
    outputs.update({f"Rerun recording ({p.name})": p for p in files})
    if why:
        notes.append(f"Rerun recording skipped: {why}")
    return outputs


def _deploy(study: StudyData, settings: StudySettings, out: Path) -> tuple[dict[int, dict[str, Any]], str]:
    """Finding 6: each seed's Agent-3 behind the aleatoric monitor (min-max, threshold 0.6), kinematic."""
    from flightuq.workflows.common import RecordingOptions
    from flightuq.workflows.deploy import DeployOptions, deploy

    if settings.deploy_episodes == 0:
        return {}, "not run: study.deploy_episodes = 0"
    found: dict[int, dict[str, Any]] = {}
    errors = []
    for seed, run in sorted(study.agents().get(AGENT_3, {}).items()):
        if run.folder is None or not (run.folder / MODEL_FILE).is_file():
            continue
        options = DeployOptions(
            run=run.folder,
            episodes=settings.deploy_episodes,
            seed=settings.eval_seed,
            channel="aleatoric",
            normalise="minmax",
            threshold=0.6,
            contingency="descend-uncertainty",  # the paper's heuristic, whatever deploy's default
            out=out / _safe(run.key),
            recording=RecordingOptions(record=False),
        )
        try:
            result = deploy(options, say=lambda _line: None)
        except FlightUQError as e:  # a run the deployment refuses (its message says why); a bug fails
            errors.append(f"{run.key}: {type(e).__name__}: {e}".splitlines()[0])
            continue
        found[seed] = {"episodes": result.monitored, "figure": result.figure, "run": run}
    if not found:
        return {}, "not run: " + ("; ".join(errors) if errors else "no Agent-3 run with a final model")
    return found, "; ".join(f"deployment failed for {e}" for e in errors)


def _figure_2_source(
    study: StudyData, deployments: dict[int, dict[str, Any]], cache: Path, say: Callable[[str], None]
) -> tuple[FieldSnapshot | None, RunData, list[Any], str] | None:
    """(aleatoric field, run, monitored episodes, caption) of the lowest seed's Agent-3: the field at its
    final step (a snapshot, else computed from its last checkpoint)."""
    from flightuq.study.field_snapshots import fill_fields

    agent3 = study.agents().get(AGENT_3, {})
    if not agent3:
        return None
    seed = min(deployments) if deployments else min(agent3)
    run = agent3[seed]
    fill_fields(run, (run.steps_done,), cache / "fields" / _safe(run.key), say)
    # The final agent's field; else the latest snapshot there is (its step is in the caption).
    snap = run.snapshot(run.steps_done) or (run.fields[max(run.fields)] if run.fields else None)
    episodes = deployments.get(seed, {}).get("episodes", ())
    caption = (
        f"Figure 2: Agent-3 seed {seed} (of n = {len(agent3)} seeds), aleatoric field at step "
        f"{snap.step if snap else run.steps_done:,} (min-max)\n"
        + (
            f"n = {len(episodes)} monitored flights: policy green, heuristic purple"
            if episodes
            else "no deployment flown"
        )
    )
    return snap, run, list(episodes), caption


def _stored_settings(source: Path) -> tuple[StudySettings, str]:
    """The [study] table of the sweep.toml a sweep folder keeps (the defaults without one). Where it sets
    no field_steps (a plain `flightuq sweep`, or no sweep.toml), the steps the runs' own snapshots were
    taken at (the first four), else the paper's 100-400 k."""
    import dataclasses

    from flightuq.study.data import load_runs
    from flightuq.study.settings import StudySettings

    path = source / "sweep.toml"
    data = read_toml(path) if path.is_file() else {}
    table = data.get("study", {})
    settings = StudySettings.from_table(table, path)
    if "field_steps" not in table:
        written = sorted({step for run in load_runs(source) for step in run.fields})
        if len(written) >= 2:
            settings = dataclasses.replace(settings, field_steps=tuple(written[:4]))
    name = data.get("sweep", {}).get("name", source.resolve().name)
    return settings, f"Study report: {name}"


def _plain(verdict: Verdict) -> dict[str, Any]:
    data = asdict(verdict)
    data["per_seed"] = {str(k): v for k, v in verdict.per_seed.items()}
    return data


def _safe(key: str) -> str:
    return key.replace("/", "__")
