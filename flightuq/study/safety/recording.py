"""A Rerun recording of a few representative paired episodes (`deploy`'s flight recorder): on the kinematic
shift where the policy alone failed most, the first agent's starts where the policy failed and the monitor
did not (then any), each flown by the policy alone and monitored, labelled so."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flightuq.study.safety.cells import cell_path, has_cell, read_cell
from flightuq.study.safety.design import MONITOR, POLICY, SafetyDesign

RECORDING_FILE = "pairs.rrd"


def choose_pairs(design: SafetyDesign, folder: Path, agent: str) -> tuple[str, str, list[int]] | None:
    """(shift, monitored arm, start seeds) to record, or None when nothing was flown."""
    monitored = [a for a in design.arms if a.kind == MONITOR]
    if not monitored or design.recorded_pairs == 0:
        return None
    arm = next((a for a in monitored if a.channel == "both" and a.contingency == "baseline"), monitored[0])
    best: tuple[int, str] | None = None
    for shift in design.shifts:
        if shift.backend != "kinematic" or not has_cell(folder, agent, shift.name, POLICY):
            continue
        if not has_cell(folder, agent, shift.name, arm.name):
            continue
        failures = sum(r["failed"] for r in read_cell(cell_path(folder, agent, shift.name, POLICY)).rows)
        if best is None or failures > best[0]:
            best = (failures, shift.name)
    if best is None:
        return None
    shift = best[1]
    policy = {r["seed"]: r for r in read_cell(cell_path(folder, agent, shift, POLICY)).rows}
    mine = {r["seed"]: r for r in read_cell(cell_path(folder, agent, shift, arm.name)).rows}
    rescued = [s for s in sorted(policy) if policy[s]["failed"] and not mine[s]["failed"]]
    rest = [s for s in sorted(policy) if s not in rescued]
    return shift, arm.name, (rescued + rest)[: design.recorded_pairs]


def record_pairs(design: SafetyDesign, folder: Path, agents: dict[str, Path], recording: Any) -> Path | None:
    """Fly and record the chosen pairs into folder/pairs.rrd; its path, or None when none were chosen."""
    if not agents:
        return None
    agent = sorted(agents)[0]
    chosen = choose_pairs(design, folder, agent)
    if chosen is None:
        return None
    shift_name, arm_name, seeds = chosen
    import gymnasium as gym

    from flightuq.deployment.monitored import monitored_controller
    from flightuq.episodes.loop import fly_episode
    from flightuq.registration import KINEMATIC_ID
    from flightuq.study.safety.design import DWELL
    from flightuq.study.safety.flying import load_setup, release_of
    from flightuq.study.safety.shifts import shift_scenario
    from flightuq.workflows.common import open_recorder

    scenario = shift_scenario(design.shift(shift_name))
    setup = load_setup(agent, agents[agent])
    arm = next(a for a in design.arms if a.name == arm_name)
    monitored = monitored_controller(
        scenario,
        setup.source,
        setup.normaliser,
        policy=setup.policy,
        channel=arm.channel,
        engage=arm.threshold,
        release=release_of(arm.threshold),
        dwell=DWELL,
        contingency=arm.contingency,
    )
    recorder = open_recorder("flight", recording, folder, RECORDING_FILE, label="safety", scenario=scenario)
    if recorder is None:
        return None
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    try:
        for k, seed in enumerate(seeds):
            recorder.log_episode(k, fly_episode(env, setup.policy, index=k, seed=seed), label="policy-only")
            recorder.log_episode(k, fly_episode(env, monitored, index=k, seed=seed), label=arm_name)
    finally:
        env.close()
        recorder.close()
    return folder / RECORDING_FILE if recording.record else None
