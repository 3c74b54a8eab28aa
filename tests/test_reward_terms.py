"""`reward_terms`: the reward split by term, in the task, both single envs and the native vector env.

Each term is checked against its formula, and the terms must add up (in their order) to the reward exactly,
on a step where the aircraft is detected, one where it reaches the goal, and with both penalty charges.
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import flightuq  # noqa: F401 (registers the ids)
from flightuq.dynamics.kinematic import KinematicModel
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID
from flightuq.scenario import load_scenario, parse_scenario
from flightuq.task.task import Task

PAPER = load_scenario("paper")
NAMES = ["heading", "success_bonus", "detection_penalty"]
BONUS, PENALTY = PAPER.reward.success_bonus, PAPER.reward.detection_penalty
CHARGES = ["on_detection", "expected"]
AT_DETECTOR = {"lat_deg": 0.0, "lon_deg": 1.5, "heading_deg": -80.0}  # 1 km on, p_d = 0.99: detected
AT_GOAL = {"lat_deg": 0.5, "lon_deg": 0.005, "heading_deg": -80.0}  # crosses lon 0 in its first decision


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def charged(charge: str, scenario=PAPER):
    return dataclasses.replace(
        scenario, reward=dataclasses.replace(scenario.reward, detection_penalty_charge=charge)
    )


def added(terms: dict) -> float | np.ndarray:
    """The terms added one by one in their order (not `sum()`: from Python 3.12 it compensates float sums)."""
    values = list(terms.values())
    total = values[0]
    for v in values[1:]:
        total = total + v
    return total


def expected_terms(charge: str, heading_deg: float, p_d: float, detected: bool, success: bool) -> dict:
    h = ((heading_deg + 90.0 + 180.0) % 360.0 - 180.0) / PAPER.reward.heading_scale_deg
    penalty = PENALTY * (p_d if charge == "expected" else float(detected))
    return {"heading": math.exp(-h * h), "success_bonus": BONUS * success, "detection_penalty": -penalty}


@pytest.mark.parametrize("charge", CHARGES)
def test_task_terms_follow_their_formulas_and_sum_to_the_reward(charge):
    """Array path (four aircraft: detected, at the goal, undetected near the detector, far) and scalar path."""
    task = Task(charged(charge))
    assert [t.name for t in task.reward_terms] == NAMES
    lat = np.array([0.0, 0.5, 12_000.0 / 110_574.0, 1.0])
    lon = np.array([1.5, -0.001, 1.5, 2.0])
    heading = np.array([-90.0, -60.0, 30.0, 170.0])
    uniforms = np.array([0.5, 0.5, 0.999, 0.5])
    state = KinematicModel(PAPER).initial_state(lat, lon, heading)
    step = task.evaluate(state, np.ones(4, dtype=np.int64), uniforms)
    ctx = step.context
    assert ctx.detected.tolist() == [True, False, False, False]
    assert ctx.success.tolist() == [False, True, False, False]
    assert list(step.reward_terms) == NAMES
    np.testing.assert_array_equal(added(step.reward_terms), step.reward)
    for i in range(4):
        want = expected_terms(charge, heading[i], ctx.p_d[i], ctx.detected[i], ctx.success[i])
        for name in NAMES:
            assert step.reward_terms[name][i] == pytest.approx(want[name], rel=1e-12, abs=1e-300), name
        one = task.evaluate(KinematicModel(PAPER).initial_state(lat[i], lon[i], heading[i]), 1, uniforms[i])
        assert {k: float(v) for k, v in one.reward_terms.items()} == {
            k: float(v[i]) for k, v in step.reward_terms.items()
        }
        assert added(one.reward_terms) == one.reward == step.reward[i]


def test_no_negative_zero_penalty_away_from_detectors():
    """An undetected on-detection step reports a penalty of +0.0, not -0.0 (it shows in JSON reports)."""
    task = Task(charged("on_detection"))
    step = task.evaluate(KinematicModel(PAPER).initial_state(1.0, 2.0, -90.0), 1, 0.5)
    assert math.copysign(1.0, step.reward_terms["detection_penalty"]) == 1.0


@pytest.mark.parametrize("env_id", [KINEMATIC_ID, JSBSIM_ID])
@pytest.mark.parametrize("charge", CHARGES)
def test_single_env_info_terms_sum_to_the_reward_on_detection_and_success(env_id, charge):
    env = gym.make(env_id, scenario=charged(charge))
    for start, outcome in ((AT_DETECTOR, "detected"), (AT_GOAL, "success")):
        _, info = env.reset(seed=1, options=start)
        assert info["reward_terms"] == dict.fromkeys(NAMES, 0.0)  # nothing earned at the start
        _, reward, terminated, _, info = env.step(np.zeros(1, np.float32))
        terms = info["reward_terms"]
        assert terminated and info["outcome"] == outcome
        assert list(terms) == NAMES and all(type(v) is float for v in terms.values())
        assert added(terms) == reward
        want = expected_terms(
            charge, info["heading_deg"], info["p_d"], outcome == "detected", outcome == "success"
        )
        assert terms == pytest.approx(want, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("charge", CHARGES)
def test_vector_env_terms_are_arrays_that_sum_to_the_reward_across_ends_and_resets(charge):
    """Aircraft start anywhere on lat 0 between the goal and the detector, flying west: those east of it fly
    over it (detections), the others reach the goal (successes); every step must add up, and aircraft
    being reset report 0 for every term."""
    scenario = charged(
        charge,
        parse_scenario(
            {
                "start": {"lat_deg": 0.0, "lon_deg": [0.0, 1.6], "heading_deg": -90.0},
                "detectors": [{"lat_deg": 0.0, "lon_deg": 1.5}],
                "reward": {"success_bonus": BONUS, "detection_penalty": PENALTY},
            }
        ),
    )
    m = 32
    venv = gym.make_vec(KINEMATIC_ID, num_envs=m, vectorization_mode="vector_entry_point", scenario=scenario)
    _, info = venv.reset(seed=3)
    np.testing.assert_array_equal(np.stack([info["reward_terms"][k] for k in NAMES]), np.zeros((3, m)))
    restarting = np.zeros(m, bool)
    seen = set()
    for _ in range(200):
        _, reward, terminated, truncated, info = venv.step(np.zeros((m, 1), np.float32))
        terms = {k: info["reward_terms"][k] for k in NAMES}
        assert all(info["reward_terms"]["_" + k].all() for k in NAMES) and info["_reward_terms"].all()
        assert all(v.shape == (m,) for v in terms.values())
        np.testing.assert_array_equal(added(terms), reward)
        assert not np.any(np.stack(list(terms.values()))[:, restarting])  # reset aircraft earn nothing
        detected, success = info["detected"], info["success"]
        np.testing.assert_array_equal(terms["success_bonus"], np.where(success, BONUS, 0.0))
        if charge == "on_detection":
            np.testing.assert_array_equal(terms["detection_penalty"], np.where(detected, -PENALTY, 0.0))
        else:
            live = ~restarting
            np.testing.assert_allclose(
                terms["detection_penalty"][live], -PENALTY * info["p_d"][live], rtol=1e-12
            )
        seen.update(info["outcome"][info["_outcome"]])
        restarting = terminated | truncated
    assert {"detected", "success"} <= seen


def test_heading_weight_scales_the_shaping_and_zero_makes_the_task_sparse():
    base = load_scenario("paper").to_dict()
    env = {}
    for w in (1.0, 0.5, 0.0):
        data = {**base, "reward": {**base["reward"], "heading_weight": w}}
        env[w] = gym.make("flightuq/HeadingKinematic-v0", scenario=parse_scenario(data))
    got = {}
    for w, e in env.items():
        e.reset(seed=4, options={"lat_deg": 0.6, "heading_deg": -60.0})
        got[w] = e.step(np.zeros(1, np.float32))[4]["reward_terms"]
    assert got[1.0]["heading"] == pytest.approx(np.exp(-((30.0 / 60.0) ** 2)), abs=1e-3)
    assert got[0.5]["heading"] == 0.5 * got[1.0]["heading"] and got[0.0]["heading"] == 0.0
    assert got[0.0]["detection_penalty"] == got[1.0]["detection_penalty"]
