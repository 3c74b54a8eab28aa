"""What is left to fly, and flying it: one job per (agent, shift) (its arms in order, a random control after
the monitored arm it copies), run in a local process pool or as Ray tasks.

Phase 1 flies each agent's held-out calibration flights (the conformal thresholds need them); phase 2 every
(agent, shift). A job skips every cell already in the folder; locally each cell is written as it ends, on Ray
the driver writes the cells a task returns. Workers are spawned with one torch thread each, as the sweep's.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from flightuq.study.pool_worker import init_worker, one_torch_thread
from flightuq.study.safety.cells import Cell, cell_path, has_cell, read_cell, write_cell
from flightuq.study.safety.design import CALIBRATION, CONFORMAL, POLICY, RANDOM, Arm, SafetyDesign

POLL_S = 1.0


@dataclass(frozen=True)
class Job:
    agent: str
    run: str  # the agent's run folder
    shift: str  # a design shift, or CALIBRATION
    arms: tuple[str, ...]  # the arms still to fly, in order
    thresholds: dict[str, float] = field(default_factory=dict)  # conformal arm -> its calibrated threshold
    switching: dict[str, dict[str, Any]] = field(default_factory=dict)  # monitored arm -> measured switching


def plan_jobs(
    design: SafetyDesign,
    folder: Path,
    agents: dict[str, Path],
    shifts: tuple[str, ...],
    phase: str,
) -> list[Job]:
    """The jobs of `phase` ("calibration" or "shifts") with cells still missing in `folder`."""
    from flightuq.study.safety.measures import calibrated_thresholds

    jobs = []
    for agent, run in agents.items():
        if phase == CALIBRATION:
            if not has_cell(folder, agent, CALIBRATION, POLICY):
                jobs.append(Job(agent, str(run), CALIBRATION, (POLICY,)))
            continue
        calibration = read_cell(cell_path(folder, agent, CALIBRATION, POLICY))
        thresholds = calibrated_thresholds(calibration, design)
        for name in shifts:
            arms = design.arms_of(design.shift(name))
            missing = tuple(a.name for a in arms if not has_cell(folder, agent, name, a.name))
            if not missing:
                continue
            switching = {}
            for a in arms:
                if (
                    a.kind == RANDOM
                    and a.name in missing
                    and has_cell(folder, agent, name, a.control_of or "")
                ):
                    monitored = read_cell(cell_path(folder, agent, name, a.control_of or ""))
                    switching[monitored.arm] = monitored.switching or {}
            jobs.append(Job(agent, str(run), name, missing, thresholds, switching))
    return jobs


def fly_job(job: Job, design: SafetyDesign) -> Iterator[Cell]:
    """The job's cells, one by one as each arm's flights end."""
    from flightuq.deployment.random_switching import switching_rates
    from flightuq.study.safety.flying import fly_arm, load_setup
    from flightuq.study.safety.shifts import shift_scenario

    setup = load_setup(job.agent, Path(job.run))
    if job.shift == CALIBRATION:
        from flightuq.run_files import parse_run_scenario

        scenario = parse_run_scenario(setup.agent.scenario, job.run)
        backend, episodes, first = "kinematic", design.calibration_episodes, design.calibration_seed
        arms = (Arm(POLICY),)
    else:
        shift = design.shift(job.shift)
        scenario, backend = shift_scenario(shift), shift.backend
        episodes, first = design.episodes_of(shift), design.episode_seed
        arms = tuple(a for a in design.arms_of(shift) if a.name in job.arms)
    seeds = range(first, first + episodes)
    switching = dict(job.switching)
    for arm in arms:
        t0 = time.perf_counter()
        control = None
        if arm.kind == RANDOM:
            control = switching.get(arm.control_of or "")
            if control is None:
                raise RuntimeError(f"{job.agent} {job.shift}: {arm.name} before {arm.control_of}")
        threshold = job.thresholds.get(arm.name) if arm.kind == CONFORMAL else None
        flights = fly_arm(setup, scenario, backend, arm, seeds, threshold=threshold, control=control)
        measured = switching_rates(flights.episodes).to_dict() if arm.monitored else None
        if measured is not None:
            switching[arm.name] = measured
        yield Cell(
            job.agent,
            job.shift,
            arm.name,
            backend,
            flights.rows,
            threshold=None if arm.kind in ("policy", "baseline") else _finite(flights.threshold),
            # A random control keeps the rates it copied (its own lanes measure the same, within noise).
            switching=measured if arm.kind != RANDOM else control,
            wall_s=time.perf_counter() - t0,
            scores=flights.scores if arm.kind == POLICY else None,
        )


def _finite(value: float) -> float | None:
    import math

    return value if math.isfinite(value) else None


# ---- running


def _local_job(job: Job, config: str, folder: str) -> list[str]:
    """A local worker: fly the job, writing each cell as it ends; returns the cells' arm names."""
    from flightuq.study.safety.design import load_design

    design = load_design(Path(config))
    done = []
    for cell in fly_job(job, design):
        write_cell(Path(folder), cell)
        done.append(cell.arm)
    return done


def _ray_job(job: Job, config: str, text: str, bundle: bytes) -> list[Cell]:
    """A Ray task: the agent's run unpacked into a temporary folder, the job's cells returned."""
    import os
    import shutil
    import tempfile

    from flightuq.study.bundle import install
    from flightuq.study.safety.design import load_design

    work = tempfile.mkdtemp(prefix="flightuq-safety-")
    try:
        run = Path(work) / "run"
        install(bundle, run)
        design = load_design(Path(config), text=text)
        home = os.getcwd()
        os.chdir(work)
        try:
            return list(fly_job(Job(**{**job.__dict__, "run": str(run)}), design))
        finally:
            os.chdir(home)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_jobs(
    jobs: list[Job],
    *,
    config: Path,
    folder: Path,
    runs_on: str,
    workers: int,
    address: str | None = None,
    say: Callable[[str], None] = print,
) -> list[str]:
    """Fly `jobs`; returns one line per failed job (the others go on)."""
    if not jobs:
        return []
    if runs_on == "ray":
        return _run_ray(jobs, config, folder, workers, address, say)
    failures = []
    if workers <= 1:
        one_torch_thread()
        for job in jobs:
            try:
                _local_job(job, str(config), str(folder))
                say(f"  {job.agent} {job.shift}: {len(job.arms)} arm(s) flown")
            except Exception as e:  # a job that raised: said, the others go on
                failures.append(_failed(job, e))
        return failures
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=init_worker)
    try:
        futures = {pool.submit(_local_job, job, str(config), str(folder)): job for job in jobs}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for future in finished:
                job = futures[future]
                if (error := future.exception()) is not None:
                    failures.append(_failed(job, error))
                else:
                    say(f"  {job.agent} {job.shift}: {len(job.arms)} arm(s) flown")
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)  # the cells written so far stay
        raise
    pool.shutdown()
    return failures


def _run_ray(
    jobs: list[Job], config: Path, folder: Path, workers: int, address: str | None, say: Callable[[str], None]
) -> list[str]:
    from flightuq.ray_cluster import join_ray
    from flightuq.study.bundle import pack

    ray, started = join_ray("--runs-on ray", address, workers)  # no address: a fresh local instance
    failures = []
    refs: dict[Any, Job] = {}
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_ray_job)
        bundles = {run: pack(Path(run))[0] for run in {j.run for j in jobs}}
        text = config.read_text()
        refs.update({task.remote(job, str(config), text, bundles[job.run]): job for job in jobs})
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=POLL_S)
            for ref in ready:
                job = refs[ref]
                try:
                    for cell in ray.get(ref):
                        write_cell(folder, cell)
                    say(f"  {job.agent} {job.shift}: {len(job.arms)} arm(s) flown")
                except Exception as e:
                    failures.append(_failed(job, getattr(e, "cause", None) or e))
    except BaseException:
        # Ctrl-C: stop the flights (on an external cluster they would fly on); the cells written so far stay
        for ref in refs:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
    return failures


def _failed(job: Job, error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{job.agent} {job.shift}: {type(error).__name__}: {text[0] if text else ''}"
