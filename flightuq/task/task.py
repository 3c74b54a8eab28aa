"""The task contract shared by every dynamics backend: observation, reward, termination, info.

A backend only moves aircraft; `Task.evaluate` turns the new state (and the env's uniform draws for
detection) into reward, terminated, truncated and the outcome. Reward terms and termination conditions are
small pieces (`rewards.py`, `terminations.py`) composed from the scenario.

Order within a decision: a backend failure ends the episode first; otherwise detection is sampled at the
new position; an undetected aircraft on or past the goal line succeeds; an episode that reaches the step
limit without any of these is truncated.
"""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.dynamics.state import AircraftState
from flightuq.numeric import namespace
from flightuq.scenario import Scenario
from flightuq.task.context import DecisionContext
from flightuq.task.geometry import GeometryModel
from flightuq.task.observation import Observer
from flightuq.task.rewards import (
    DetectionPenalty,
    ExpectedDetectionPenalty,
    HeadingReward,
    RewardTerm,
    SuccessBonus,
)
from flightuq.task.terminations import DetectionModel, goal_crossed, step_limit_reached

# Outcome codes per aircraft; OUTCOMES[code] is the name reported in info["outcome"].
RUNNING, SUCCESS, DETECTED, TRUNCATED, FAILURE = range(5)
OUTCOMES = ("running", "success", "detected", "truncated", "failure")


@dataclass
class TaskStep:
    """What one decision yields: arrays of shape (n,) for n aircraft, or scalars for one."""

    observation: np.ndarray  # (n, obs_size) float32, or (obs_size,) for one aircraft
    reward: Any
    reward_terms: dict[str, Any]  # each term's value by its `name`, in the task's order; they sum to `reward`
    terminated: Any
    truncated: Any
    outcome: Any  # int codes, RUNNING while the episode goes on
    context: DecisionContext


class Task:
    """The paper's heading task as set by a scenario."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.geometry = GeometryModel(scenario)
        self.observer = Observer(scenario, self.geometry)
        self.detection = DetectionModel(scenario.detectors)
        penalty = (
            ExpectedDetectionPenalty
            if scenario.reward.detection_penalty_charge == "expected"
            else DetectionPenalty
        )
        self.reward_terms: tuple[RewardTerm, ...] = (
            HeadingReward(
                scenario.goal.heading_deg, scenario.reward.heading_scale_deg, scenario.reward.heading_weight
            ),
            SuccessBonus(scenario.reward.success_bonus),
            penalty(scenario.reward.detection_penalty),
        )
        names = [term.name for term in self.reward_terms]
        assert len(set(names)) == len(names), f"reward term names must be unique: {names}"
        self.max_decisions = scenario.timing.max_decisions
        self.max_heading_change_deg = scenario.action.max_heading_change_deg

    def heading_change_deg(self, action: Any) -> Any:
        """Action in [-1, 1] (clipped) -> heading change in degrees (array in, array out; float in, float out)."""
        if isinstance(action, np.ndarray):
            return np.clip(action.astype(np.float64), -1.0, 1.0) * self.max_heading_change_deg
        return min(max(float(action), -1.0), 1.0) * self.max_heading_change_deg

    def start(self, state: AircraftState) -> tuple[np.ndarray, Any, Any]:
        """Observation, p_d and nearest-detector distance at the start of an episode."""
        geometry = self.geometry.measure(state.lat_deg, state.lon_deg, state.cells)
        obs = self.observer.from_geometry(geometry, state.heading_deg, _wind(state))
        return obs, self.detection.probability(geometry.detector_distance_m), geometry.nearest_detector_m

    def evaluate(self, state: AircraftState, decisions: Any, uniforms: Any) -> TaskStep:
        """Score the state reached after `decisions` decisions; `uniforms` are U[0,1) draws for detection.

        Arrays in (n aircraft) give arrays out; a float state (one aircraft) gives floats, bools and an int
        outcome, with the observation of shape (size,).
        """
        xp = namespace(state.lat_deg)
        geometry = self.geometry.measure(state.lat_deg, state.lon_deg, state.cells)
        if state.failure is None:
            failure = False if xp is not np else np.zeros(state.n, dtype=bool)
        elif xp is np:
            failure = np.array([f is not None for f in state.failure], dtype=bool)
        else:
            failure = state.failure[0] is not None
        ok = xp.logical_not(failure)
        p_d = self.detection.probability(geometry.detector_distance_m)
        detected = xp.logical_and(self.detection.sample(p_d, uniforms), ok)
        success = xp.logical_and(
            goal_crossed(geometry.goal_distance_m), xp.logical_and(xp.logical_not(detected), ok)
        )
        ctx = DecisionContext(state, geometry, decisions, p_d, detected, success, failure)

        terms = {term.name: term(ctx) for term in self.reward_terms}
        # Added in the terms' order, so adding up `reward_terms` in that order gives the reward to the bit.
        reward = functools.reduce(operator.add, terms.values())
        terminated = xp.logical_or(failure, xp.logical_or(detected, success))
        truncated = xp.logical_and(
            step_limit_reached(decisions, self.max_decisions), xp.logical_not(terminated)
        )
        where = xp.where
        outcome = where(
            failure,
            FAILURE,
            where(detected, DETECTED, where(success, SUCCESS, where(truncated, TRUNCATED, RUNNING))),
        )
        obs = self.observer.from_geometry(geometry, state.heading_deg, _wind(state))
        return TaskStep(obs, reward, terms, terminated, truncated, outcome, ctx)

    def zero_terms(self) -> dict[str, float]:
        """Every term at 0.0: the `reward_terms` of a state reached by no decision (an episode's start)."""
        return dict.fromkeys((term.name for term in self.reward_terms), 0.0)


def _wind(state: AircraftState) -> tuple[Any, Any] | None:
    return None if state.wind_north_mps is None else (state.wind_north_mps, state.wind_east_mps)
