"""Reward terms, detection and termination against their formulas, for array and scalar paths alike."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightuq.dynamics.kinematic import KinematicModel
from flightuq.geodesy import inverse
from flightuq.scenario import load_scenario, parse_scenario
from flightuq.task.observation import Observer, observation_names
from flightuq.task.task import DETECTED, FAILURE, RUNNING, SUCCESS, TRUNCATED, Task
from flightuq.task.terminations import DetectionModel

PAPER = load_scenario("paper")


def _charged(scenario, charge):
    return dataclasses.replace(
        scenario, reward=dataclasses.replace(scenario.reward, detection_penalty_charge=charge)
    )


def _state(lat, lon, heading, model=None):
    return (model or KinematicModel(PAPER)).initial_state(lat, lon, heading)


@pytest.mark.parametrize("heading", [-90.0, -60.0, 0.0, 90.0, 179.0, -179.0])
def test_heading_reward_is_exp_minus_h_over_60_squared(heading):
    task = Task(load_scenario("paper-strict"))  # heading term alone
    h = (heading + 90.0 + 180.0) % 360.0 - 180.0
    far = 1.0  # lat 1°: ~111 km from the detector, p_d ~ 0
    scalar = task.evaluate(_state(far, 2.0, heading), 1, 0.5)
    vector = task.evaluate(
        _state(np.array([far]), np.array([2.0]), np.array([heading])), np.array([1]), np.array([0.5])
    )
    assert scalar.reward == pytest.approx(math.exp(-((h / 60.0) ** 2)), rel=1e-12)
    assert vector.reward[0] == scalar.reward


def test_detection_probability_formula_and_combination():
    for d in (0.0, 5_000.0, 10_000.0, 20_000.0):
        assert DetectionModel(PAPER.detectors).probability([d]) == pytest.approx(math.exp(-((d / 1e4) ** 2)))
    two = parse_scenario(
        {"detectors": [{"lat_deg": 0.0, "lon_deg": 1.0, "range_m": 5000.0}, {"lat_deg": 0.0, "lon_deg": 2.0}]}
    )
    p1, p2 = math.exp(-((4000 / 5000) ** 2)), math.exp(-((7000 / 10000) ** 2))
    assert DetectionModel(two.detectors).probability([4000.0, 7000.0]) == pytest.approx(
        1 - (1 - p1) * (1 - p2)
    )


def test_p_d_uses_the_geodesic_distance_to_the_detector():
    task = Task(PAPER)
    lat, lon = 0.05, 1.52
    d, _ = inverse(lat, lon, 0.0, 1.5)
    step = task.evaluate(_state(lat, lon, -90.0), 1, 1.0)
    assert step.context.p_d == pytest.approx(math.exp(-((d / 10_000.0) ** 2)), rel=1e-12)
    assert step.context.geometry.nearest_detector_m == d


def test_detection_success_truncation_and_their_rewards():
    task = Task(_charged(PAPER, "on_detection"))
    bonus, penalty = PAPER.reward.success_bonus, PAPER.reward.detection_penalty
    at_detector = task.evaluate(_state(0.0, 1.5, -90.0), 5, 0.999)  # p_d = 1 > u
    assert (at_detector.outcome, at_detector.terminated, at_detector.truncated) == (DETECTED, True, False)
    assert at_detector.reward == pytest.approx(1.0 - penalty)
    past_goal = task.evaluate(_state(0.0, -0.001, -90.0), 5, 0.5)
    assert (past_goal.outcome, past_goal.terminated) == (SUCCESS, True)
    assert past_goal.reward == pytest.approx(1.0 + bonus)
    limit = PAPER.timing.max_decisions
    running = task.evaluate(_state(1.0, 2.0, -90.0), limit - 1, 0.5)
    assert (running.outcome, running.terminated, running.truncated) == (RUNNING, False, False)
    cut = task.evaluate(_state(1.0, 2.0, -90.0), limit, 0.5)
    assert (cut.outcome, cut.terminated, cut.truncated) == (TRUNCATED, False, True)
    failed = _state(0.0, 1.5, -90.0)
    failed.failure = ["nan"]
    step = task.evaluate(failed, 1, 0.0)
    assert (step.outcome, step.terminated, step.context.detected) == (FAILURE, True, False)


def test_expected_charge_is_p_d_times_penalty_on_every_decision():
    """Near the detector, undetected and detected alike pay p_d x penalty, on the array and the scalar path;
    a failed state pays nothing."""
    task = Task(_charged(PAPER, "expected"))
    penalty = PAPER.reward.detection_penalty
    lat = 12_000.0 / 110_574.0  # ~12 km north of the detector
    uniforms = (0.999, 0.0)  # the first aircraft goes undetected, the second is detected
    vector = task.evaluate(
        _state(np.full(2, lat), np.full(2, 1.5), np.full(2, -90.0)),
        np.ones(2, dtype=np.int64),
        np.array(uniforms),
    )
    scalar = [task.evaluate(_state(lat, 1.5, -90.0), 1, u) for u in uniforms]
    p_d = float(vector.context.p_d[0])
    assert 0.1 < p_d < 0.5
    charged = pytest.approx(1.0 - penalty * p_d, rel=1e-12)
    assert vector.outcome.tolist() == [RUNNING, DETECTED] == [s.outcome for s in scalar]
    assert vector.reward.tolist() == [charged, charged] == [s.reward for s in scalar]
    failed = _state(lat, 1.5, -90.0)
    failed.failure = ["nan"]
    assert task.evaluate(failed, 1, 0.0).reward == pytest.approx(1.0, rel=1e-12)


def test_expected_and_on_detection_charges_have_the_same_mean():
    """Over many aircraft at one spot, the sampled penalty averages to the expected charge (4.5 sigma)."""
    n = 20_000
    lat = np.full(n, 9_000.0 / 110_574.0)
    state = _state(lat, np.full(n, 1.5), np.full(n, -90.0))
    u = np.random.default_rng(1).random(n)
    decisions = np.ones(n, dtype=np.int64)
    sampled = Task(_charged(PAPER, "on_detection")).evaluate(state, decisions, u)
    expected = Task(_charged(PAPER, "expected")).evaluate(state, decisions, u)
    assert np.ptp(expected.reward) == 0.0  # no sampling in the expected charge
    sigma = sampled.reward.std() / math.sqrt(n)
    assert abs(sampled.reward.mean() - expected.reward[0]) < 4.5 * sigma


def test_empirical_detection_frequency_matches_p_d():
    """At a fixed 8 km the sampled detection rate agrees with p_d within a 4.5-sigma binomial band."""
    task = Task(PAPER)
    n = 20_000
    lat = np.full(n, 8_000.0 / 110_574.0)  # ~8 km north of the detector
    state = _state(lat, np.full(n, 1.5), np.full(n, -90.0))
    u = np.random.default_rng(0).random(n)
    step = task.evaluate(state, np.ones(n, dtype=np.int64), u)
    p = float(step.context.p_d[0])
    assert 0.4 < p < 0.6
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(step.context.detected.mean() - p) < 4.5 * sigma


def test_observation_table_matches_formulas():
    two = parse_scenario({"detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}, {"lat_deg": 0.5, "lon_deg": 1.0}]})
    obs = Observer(two).observe(0.2, 2.0, 30.0)[0]
    names = observation_names(two)
    assert len(obs) == len(names) == 11
    assert obs[0] == pytest.approx(math.sin(math.radians(30)), abs=1e-6)
    assert obs[2] == pytest.approx(2.0 * 111_319.49 * math.cos(math.radians(0.2)) / 1e5, rel=1e-4)
    assert obs[3] == pytest.approx(math.sin(math.radians(-90 - 30)), abs=1e-6)
    d, az = inverse(0.2, 2.0, 0.5, 1.0)
    j = names.index("detector1_distance")
    assert obs[j] == pytest.approx(d / 1e5, rel=1e-6)
    assert obs[j + 1] == pytest.approx(math.sin(math.radians(az - 30)), abs=1e-6)
    assert obs[j + 2] == pytest.approx(math.cos(math.radians(az - 30)), abs=1e-6)


def test_observation_on_a_grid_equals_pointwise():
    lat, lon, hdg = np.meshgrid(np.linspace(-0.5, 0.5, 4), np.linspace(0, 3, 5), [-90.0, 45.0], indexing="ij")
    observer = Observer(PAPER)
    grid = observer.observe(lat.ravel(), lon.ravel(), hdg.ravel())
    for k in (0, 7, 39):
        np.testing.assert_array_equal(
            grid[k],
            observer.from_geometry(
                observer.geometry.measure(float(lat.flat[k]), float(lon.flat[k])), float(hdg.flat[k])
            ),
        )
