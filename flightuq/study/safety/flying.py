"""`fly_arm`: one (agent, shift, arm)'s episodes on paired starts, as per-episode rows.

Start k of every arm is reset with `seeds[k]`, whatever flies it, so the arms of an (agent, shift) are
paired start by start. The policy alone and the baseline fly as one batch on the kinematic vector env
(`fly_batch`: sub-env i is the single-env loop's episode seeded seeds[0] + i); the monitored arms and
their random controls fly the single-episode loop behind `monitored_controller`; JSBSim flies every arm
episode by episode. This module is the one place that decides how an arm is flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.channels import POLICY as POLICY_CONTROLLER
from flightuq.registration import BACKENDS, KINEMATIC_ID
from flightuq.scenario import Scenario
from flightuq.study.safety.control import RandomMonitor, SwitchingStats, holds
from flightuq.study.safety.design import BASELINE, DWELL, POLICY, RANDOM, Arm

FAILURES = ("detected", "failure", "truncated")  # every outcome but success fails the flight


@dataclass
class AgentSetup:
    """A trained run loaded for flying: its policy, its uncertainty source and the z normaliser."""

    key: str
    run: Path
    agent: Any
    source: Any  # AgentSource
    normaliser: Any  # Normaliser
    policy: Any  # AgentController


def load_setup(key: str, run: Path) -> AgentSetup:
    """The run's final model, its buffer statistics (RUN/normalisation.json, computed on first use)."""
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.deployment.normalisation_file import NormalisationFile
    from flightuq.deployment.sources import AgentSource
    from flightuq.workflows.deploy import check_run

    model, buffer = check_run(run, needed_by=f"the safety study's agent {key}")
    agent = load_agent(run, say=lambda _line: None)
    source = AgentSource(agent)
    norm = NormalisationFile(run, model, buffer)
    norm.ensure(source, agent.buffer_observations, step=agent.step)
    return AgentSetup(key, Path(run), agent, source, norm.normaliser("z"), AgentController(agent))


@dataclass
class ArmFlights:
    """What `fly_arm` returns: one row per episode; per episode its per-decision engaged flags and, for
    the policy alone, its per-decision scores (s_e, s_a), shape (decisions, 2)."""

    rows: list[dict[str, Any]]
    engaged: list[np.ndarray]
    scores: list[np.ndarray] = field(default_factory=list)
    threshold: float = math.nan  # the engage threshold flown (z)


def row_of(episode: Any, k: int, seed: int) -> tuple[dict[str, Any], np.ndarray]:
    """An episode's row and its per-decision engaged flags (a controller other than the policy flew)."""
    decisions = len(episode.step) - 1
    names = np.asarray(episode.controller[:decisions], dtype=object)
    engaged = names != POLICY_CONTROLLER
    _, held = holds(engaged)
    outcome = str(episode.outcome)
    return (
        {
            "index": k,
            "seed": seed,
            "outcome": outcome,
            "failure": episode.failure,
            "failed": outcome in FAILURES,
            "decisions": decisions,
            "closest_m": _closest(episode),
            "contingency_decisions": int(engaged.sum()),
            "engagements": len(held),
            "switches": int(np.count_nonzero(np.diff(engaged.astype(np.int8))))
            + int(bool(engaged[:1].any())),
        },
        engaged,
    )


def _closest(episode: Any) -> float | None:
    """The episode's closest approach to a detector (m), None where the env does not report it."""
    near = episode.nearest_detector_m
    if near is None or not np.isfinite(near).any():
        return None
    return float(np.nanmin(near))


def fly_arm(
    setup: AgentSetup,
    scenario: Scenario,
    backend: str,
    arm: Arm,
    seeds: range,
    *,
    threshold: float | None = None,
    control: SwitchingStats | None = None,
) -> ArmFlights:
    """Fly `arm` from every start in `seeds` (module docstring). `threshold` overrides the arm's own (a
    conformal arm's, calibrated per agent); `control` is the switching a random arm copies."""
    if arm.kind in (POLICY, BASELINE) and backend == "kinematic":
        return _fly_batched(setup, scenario, arm, seeds)
    import gymnasium as gym

    from flightuq.episodes.loop import fly_episode

    controller, monitor = _controller(setup, scenario, arm, threshold, control)
    env = gym.make(BACKENDS[backend], scenario=scenario)
    rows, engaged, scores = [], [], []
    try:
        for k, seed in enumerate(seeds):
            if isinstance(monitor, RandomMonitor):
                monitor.seed(seed)
            episode = fly_episode(env, controller, index=k, seed=seed)
            row, flags = row_of(episode, k, seed)
            rows.append(row)
            engaged.append(flags)
            if arm.kind == POLICY:  # JSBSim: the loop scored every state at (s, pi(s))
                scores.append(_scored(setup, episode.u_e, episode.u_a, row["decisions"]))
    finally:
        env.close()
    flown = monitor.engage if monitor is not None else math.nan
    return ArmFlights(rows, engaged, scores, flown)


def _fly_batched(setup: AgentSetup, scenario: Scenario, arm: Arm, seeds: range) -> ArmFlights:
    from flightuq.controllers.baseline import BaselineController
    from flightuq.episodes.batched import fly_batch
    from flightuq.registration import make_vector_env

    if seeds.step != 1:
        raise ValueError("fly_arm: batched starts must be consecutive seeds")
    controller = setup.policy if arm.kind == POLICY else BaselineController(scenario)
    env = make_vector_env(KINEMATIC_ID, len(seeds), scenario)
    try:
        # The source scores (s, pi(s)): for the policy alone that is the action taken.
        uncertainty = (lambda obs, _action: setup.source(obs)) if arm.kind == POLICY else None
        episodes = fly_batch(env, controller, seed=seeds.start, uncertainty=uncertainty)
    finally:
        env.close()
    rows, engaged, scores = [], [], []
    for k, (seed, episode) in enumerate(zip(seeds, episodes, strict=True)):
        row, flags = row_of(episode, k, seed)
        if arm.kind == BASELINE:  # the baseline flies every decision: all of it is "contingency"
            flags = np.ones(row["decisions"], dtype=bool)
            row.update(contingency_decisions=row["decisions"], engagements=0, switches=0)
        rows.append(row)
        engaged.append(flags)
        if arm.kind == POLICY:
            scores.append(_scored(setup, episode.u_e, episode.u_a, row["decisions"]))
    return ArmFlights(rows, engaged, scores)


def _scored(setup: AgentSetup, u_e: Any, u_a: Any, decisions: int) -> np.ndarray:
    s_e, s_a = setup.normaliser.score(np.asarray(u_e[:decisions]), np.asarray(u_a[:decisions]))
    return np.stack([np.asarray(s_e, dtype=np.float64), np.asarray(s_a, dtype=np.float64)], axis=1)


def _controller(
    setup: AgentSetup,
    scenario: Scenario,
    arm: Arm,
    threshold: float | None,
    control: SwitchingStats | None,
) -> tuple[Any, Any]:
    """(controller, its monitor or None) flying `arm`."""
    if arm.kind == POLICY:
        return setup.policy, None
    if arm.kind == BASELINE:
        from flightuq.controllers.baseline import BaselineController

        return BaselineController(scenario), None
    from flightuq.deployment.monitored import monitored_controller

    engage = arm.threshold if threshold is None else threshold
    release = engage / 2 if engage > 0 else engage  # release at half the threshold, as deploy's default
    controller = monitored_controller(
        scenario,
        setup.source,
        setup.normaliser,
        policy=setup.policy,
        channel=arm.channel,
        engage=engage,
        release=release,
        dwell=DWELL,
        contingency=arm.contingency,
    )
    if arm.kind == RANDOM:
        if control is None:
            raise ValueError(f"fly_arm: {arm.name} needs the switching of {arm.control_of}")
        controller.monitor = RandomMonitor(controller.monitor, control)
        # Contingencies that read the monitor (confident-action's release) keep reading the same thresholds.
        fallback = controller.contingency
        if getattr(fallback, "monitor", None) is not None:
            fallback.monitor = controller.monitor
    return controller, controller.monitor
