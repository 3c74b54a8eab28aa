"""Sweep: train a grid of runs (a sweep config, `flightuq.study.grid`) into one folder, locally or on Ray.

Sweep folder layout:
    sweep.toml                        the config as given        plan.json     every planned run's config
    runs/<group>/<name>/              one normal run folder per run, plus
        sweep-run.json                its outcome: status, steps, wall time, where it trained
    summary.json                      the outcome of every run of the last invocation

Resumable: a run already done is skipped, a partial one resumes from its newest checkpoint, and a failed
run is reported while the others go on (the next invocation tries it again).
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.run_files import CONFIG_FILE, last_logged_step
from flightuq.workflows.options import RUNS_ON, SweepOptions

STATUSES = ("finished", "diverged", "runaway", "failed", "skipped", "interrupted", "pending")


@dataclass
class SweepResult:
    folder: Path
    outcomes: dict[str, dict[str, Any]] = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(o["status"] == status for o in self.outcomes.values())

    @property
    def failed(self) -> list[str]:
        return [k for k, o in self.outcomes.items() if o["status"] == "failed"]

    def run_folder(self, key: str) -> Path:
        return self.folder / "runs" / key


def shipped_or_file(scale: str, shipped: dict[str, str]) -> Path:
    """A study's config: studies/<shipped[scale]>.toml, or `scale` as the path of a study .toml."""
    from flightuq.resources import bundled_dir

    if scale in shipped:
        return bundled_dir("studies") / f"{shipped[scale]}.toml"
    path = Path(scale)
    if path.suffix != ".toml" or not path.is_file():
        raise ConfigError(f"--scale {scale}: must be one of {', '.join(shipped)} or a study .toml file")
    return path


def report_source(report_only: Path) -> Path:
    source = Path(report_only)
    if not source.is_dir():
        raise ConfigError(f"--report-only {source}: no such folder")
    return source


def sweep_study(config: Path, folder: Path, options: Any, say: Callable[[str], None]) -> SweepResult:
    """`sweep` of a study's config into `folder`, placed as a study command's `options` say."""
    places = ("runs_on", "workers", "address", "cpus_per_run", "progress")
    return sweep(SweepOptions(config=config, out=folder, **{k: getattr(options, k) for k in places}), say)


def sweep(options: SweepOptions, say: Callable[[str], None] = print) -> SweepResult:
    """Train every run of the sweep config that is not done yet (module docstring)."""
    # One function (over 80 lines): plan, then per run skip / resume / refuse / train, then the summary,
    # all reading and updating the same plan and summary records; split, each piece would pass them all.
    from flightuq.cores import usable_cores
    from flightuq.study.grid import load_plan
    from flightuq.study.pool import Job, run_local
    from flightuq.study.progress import SweepProgress
    from flightuq.study.runs import MARKER, read_marker, state

    _check(options)
    plan = load_plan(options.config)
    if options.runs_on == "ray":
        from flightuq.ray_cluster import check_reachable, import_ray

        # A missing Ray or an unreachable cluster fails before anything is written.
        import_ray("--runs-on ray")
        if options.address is not None:
            check_reachable(options.address)
    workers = options.workers or usable_cores()
    out = options.out or Path("runs") / f"sweep-{plan.name}"
    _check_unchanged(options.config, out, plan.runs)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "sweep.toml", plan.text)
    atomic_write(out / "plan.json", json.dumps([r.to_dict() for r in plan.runs], indent=2))

    result = SweepResult(out)
    progress = SweepProgress(plan.runs, enabled=options.progress)
    jobs = []
    for spec in plan.runs:
        folder = result.run_folder(spec.key)
        current = state(folder, spec)
        done_before = {"done": spec.config.total_steps, "partial": last_logged_step(folder)}.get(current, 0)
        progress.start(spec.key, done_before)
        if current == "done":
            marker = read_marker(folder) or {}
            # The earlier outcome (step, wall time, where it ran) stays in the summary of this invocation.
            result.outcomes[spec.key] = {
                **marker,
                "status": "skipped",
                "previous": marker.get("status", "finished"),
            }
            progress.finish(spec.key, ok=True)
        else:
            if current == "fresh" and folder.exists():
                shutil.rmtree(folder)  # a start that left no checkpoint
            jobs.append(Job(spec, folder))
    planned = {result.run_folder(r.key) for r in plan.runs}
    strays = [f for f in (out / "runs").glob("*/*") if f.is_dir() and f not in planned]
    if strays:
        say(
            f"note: {len(strays)} run folder(s) in {out / 'runs'} are not in this config (kept), e.g. {strays[0]}"
        )
    # Longest first, so the last runs to finish are short ones.
    jobs.sort(key=lambda j: last_logged_step(j.folder) - j.spec.config.total_steps)

    def on_done(job: Job, outcome: dict[str, Any]) -> None:
        outcome = {**outcome, "runs_on": options.runs_on, "ended": time.strftime("%Y-%m-%dT%H:%M:%S")}
        job.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(job.folder / MARKER, json.dumps(outcome, indent=2))
        result.outcomes[job.spec.key] = outcome
        ok = outcome["status"] != "failed"
        if ok:
            progress.advance(job.spec.key, outcome["step"])
        progress.finish(job.spec.key, ok)
        if not ok:
            progress.write(f"run {job.spec.key} failed: {outcome.get('message', '')}")

    try:
        if jobs and options.runs_on == "ray":
            from flightuq.study.remote import run_ray

            run_ray(
                jobs,
                address=options.address,
                workers=workers,
                cpus_per_run=options.cpus_per_run,
                progress=progress,
                on_done=on_done,
            )
        elif jobs:
            run_local(jobs, workers, progress, on_done)
    finally:
        progress.close()
        # Every planned run, also after an interrupt: one that ended before its result was collected is
        # read from its folder, the others say how far they got.
        for spec in plan.runs:
            if spec.key not in result.outcomes:
                result.outcomes[spec.key] = _uncollected(result.run_folder(spec.key), spec)
        atomic_write(out / "summary.json", json.dumps(result.outcomes, indent=2))
    counts = ", ".join(f"{result.count(s)} {s}" for s in STATUSES if result.count(s))
    say(f"sweep {plan.name}: {len(plan.runs)} runs ({counts}) in {out}")
    return result


def _check_unchanged(config: Path, out: Path, runs: list[Any]) -> None:
    """ConfigError, before anything in `out` is written, if a planned run's folder trained with another
    algorithm setting than `config` now gives it: skipping or resuming it would report another config's run
    as this one's, and rewriting plan.json would describe runs that are not in the folder."""
    changed = [
        (spec.key, c) for spec in runs if (c := changed_since(out / "runs" / spec.key, spec)) is not None
    ]
    if not changed:
        return
    key, what = changed[0]
    more = f" (and {len(changed) - 1} more run{'s' if len(changed) > 2 else ''})" if len(changed) > 1 else ""
    raise ConfigError(
        f"{config}: changed since the runs in {out} trained: {key}: {what}{more}; give a new --out, or delete "
        "the runs it no longer describes to train them again"
    )


def changed_since(folder: Path, spec: Any) -> str | None:
    """What in `spec`'s config differs from the config its existing run folder trained with, in a resume's
    terms (a longer budget or another buffer size may change; the algorithm may not), by sweep key; None
    for no run there or no such change."""
    import dataclasses

    from flightuq.agent.config import fixed_changes, flag_of
    from flightuq.agent.options import read_config

    path = folder / CONFIG_FILE
    if not path.is_file():
        return None
    saved, planned = read_config(path), spec.config
    if planned.agent.matmul_precision == "auto":  # the run recorded what "auto" chose on its machine
        agent = dataclasses.replace(planned.agent, matmul_precision=saved.agent.matmul_precision)
        planned = dataclasses.replace(planned, agent=agent)
    changes = fixed_changes(saved, planned)
    if not changes:
        return None
    return "; ".join(
        f"{f.name} ({flag_of(f)}) is {old!r} in the run, {new!r} in the config" for f, old, new in changes
    )


def _uncollected(folder: Path, spec: Any) -> dict[str, Any]:
    from flightuq.study.runs import read_marker, state

    current = state(folder, spec)
    if current == "done":
        return {
            **(read_marker(folder) or {"status": "finished"}),
            "step": last_logged_step(folder),
            "collected": False,
        }
    if current == "partial":
        return {"status": "interrupted", "step": last_logged_step(folder)}
    return {"status": "pending", "step": 0}


def _check(options: SweepOptions) -> None:
    if options.runs_on not in RUNS_ON:
        raise ConfigError(f"--runs-on {options.runs_on}: must be one of {', '.join(RUNS_ON)}")
    if options.workers is not None and options.workers < 1:
        raise ConfigError(f"--workers {options.workers}: must be at least 1")
    if not options.cpus_per_run > 0:
        raise ConfigError(f"--cpus-per-run {options.cpus_per_run}: must be > 0")
    if options.address is not None and options.runs_on != "ray":
        raise ConfigError("--address: only with --runs-on ray")
