"""`fly_arm`: one (agent, shift, arm)'s episodes on paired starts, as per-episode rows.

Start k of every arm is reset with `seeds[k]`, whatever flies it, so the arms of an (agent, shift) are
paired start by start. Every arm flies as one batch over the vector env's aircraft (sub-env i reset with
seeds[0] + i, which is the single-env loop's episode seeded so) through the deployment's own
`deployment.batched.fly_arm`: the study's arm (`design.Arm`) becomes a deployment `Arm` here — a conformal arm
a monitor at its calibrated threshold, a random-switching control matched to its monitored arm's measured
rates. JSBSim's vector env steps its aircraft in this process (`workers_on="inline"`: a study worker is one
core already).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.channels import POLICY as POLICY_CONTROLLER
from flightuq.registration import BACKENDS, JSBSIM_ID
from flightuq.scenario import Scenario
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
    """What `fly_arm` returns: one row per episode, the episodes themselves (their controller lanes give
    the switching a random control copies) and, for the policy alone, each episode's per-decision scores
    (s_e, s_a), shape (decisions, 2)."""

    rows: list[dict[str, Any]]
    episodes: list[Any]
    scores: list[np.ndarray] = field(default_factory=list)
    threshold: float = math.nan  # the engage threshold flown (z)


def row_of(episode: Any, k: int, seed: int) -> dict[str, Any]:
    """An episode's row: outcome, decisions, how many of them the contingency flew, hand-overs, switches."""
    decisions = episode.decisions
    engaged = np.asarray(episode.controller[:decisions], dtype=object) != POLICY_CONTROLLER
    outcome = str(episode.outcome)
    return {
        "index": k,
        "seed": seed,
        "outcome": outcome,
        "failure": episode.failure,
        "failed": outcome in FAILURES,
        "decisions": decisions,
        "closest_m": _closest(episode),
        "contingency_decisions": int(engaged.sum()),
        "engagements": int((engaged & ~np.r_[False, engaged[:-1]]).sum()),
        "switches": int(np.count_nonzero(np.diff(np.r_[False, engaged].astype(np.int8)))),
    }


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
    control: dict[str, Any] | None = None,
) -> ArmFlights:
    """Fly `arm` from every start in `seeds` (module docstring). `threshold` overrides the arm's own (a
    conformal arm's, calibrated per agent); `control` is the measured switching (`SwitchingRates.to_dict`)
    of the monitored arm a random arm copies."""
    from flightuq.deployment.batched import fly_arm as fly_deployment_arm
    from flightuq.registration import make_vector_env

    if seeds.step != 1 or not len(seeds):
        raise ValueError("fly_arm: the starts must be consecutive seeds")
    flown = deployment_arm(arm, threshold, control)
    options = {"workers_on": "inline"} if BACKENDS[backend] == JSBSIM_ID else {}
    env = make_vector_env(BACKENDS[backend], len(seeds), scenario, **options)
    try:
        episodes = fly_deployment_arm(
            env,
            scenario,
            flown,
            policy=setup.policy,
            # the baseline alone unscored: nothing reads its scores, and they would cost a forward a decision
            source=None if arm.kind == BASELINE else setup.source,
            normaliser=setup.normaliser,
            seed=seeds.start,
        )
    finally:
        env.close()
    rows = [row_of(e, k, seed) for k, (seed, e) in enumerate(zip(seeds, episodes, strict=True))]
    if arm.kind == BASELINE:  # the baseline flies every decision: all of it is "contingency", no switching
        for row in rows:
            row.update(contingency_decisions=row["decisions"], engagements=0, switches=0)
    scores = [_scores(e) for e in episodes] if arm.kind == POLICY else []
    return ArmFlights(rows, list(episodes), scores, flown.engage if flown.kind == "monitor" else math.nan)


def _scores(episode: Any) -> np.ndarray:
    n = episode.decisions
    return np.stack(
        [np.asarray(episode.u_e_norm[:n], np.float64), np.asarray(episode.u_a_norm[:n], np.float64)], axis=1
    )


def release_of(engage: float) -> float:
    """Release at half the threshold (deploy's default); a threshold <= 0 gets no hysteresis band."""
    return engage / 2 if engage > 0 else engage


NEVER = 1e300  # the engage threshold of a conformal arm whose alpha the calibration flights cannot promise


def deployment_arm(arm: Arm, threshold: float | None, control: dict[str, Any] | None) -> Any:
    """The study's arm as the deployment's `Arm` (`deployment.batched`, which flies it): a conformal arm is a
    monitor at its calibrated `threshold`, a random arm copies `control`, its monitored arm's switching."""
    from flightuq.deployment.batched import Arm as DeploymentArm

    if arm.kind in (POLICY, BASELINE):
        return DeploymentArm(arm.kind)
    if arm.kind != RANDOM:
        engage = arm.threshold if threshold is None else threshold
        engage = engage if math.isfinite(engage) else NEVER
        return DeploymentArm("monitor", arm.channel, engage, release_of(engage), DWELL, arm.contingency)
    if control is None:
        raise ValueError(f"fly_arm: {arm.name} needs the measured switching of {arm.control_of}")
    from flightuq.deployment.random_switching import matched

    rate, mean_hold = matched(control.get("rate"), control.get("mean_hold"), control.get("engagements", 0))
    return DeploymentArm(
        "random",
        arm.channel,
        release=release_of(arm.threshold),
        contingency=arm.contingency,
        rate=rate,
        mean_hold=mean_hold,
    )
