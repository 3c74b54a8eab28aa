"""The batched monitor against the single-episode loop: with an uncertainty source that is elementwise numpy
on the observation, every aircraft of `fly_monitored_batch` equals `fly_episode(monitored_controller(...))`
bit for bit (series, controller lane, events, outcome), for every contingency, with switches, dwell, NaN
scores, the contingencies' probe rows and episodes that end at different decisions; on both backends."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from flightuq.controllers.base import FunctionController
from flightuq.deployment import (
    BatchMonitor,
    Normaliser,
    fly_alone_batch,
    fly_monitored_batch,
    monitored_controller,
)
from flightuq.deployment import batched as batched_module
from flightuq.deployment.batched import policy_and_scores
from flightuq.episodes.episode import EPISODE_SERIES
from flightuq.episodes.loop import fly_episode
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID, make_vector_env
from flightuq.scenario import load_scenario, parse_scenario


def near_scenario(decisions: int = 90):
    """paper, with the goal line 44 km west of the start and a detector 11 km off it: episodes end at
    different decisions (success, detection, truncation) and pass through the source's uncertain band."""
    data = load_scenario("paper").to_dict()
    data["goal"]["at_deg"] = 2.6
    data["timing"]["max_decisions"] = decisions
    data["detectors"][0].update(lat_deg=0.05, lon_deg=2.8, range_m=2500.0)
    return parse_scenario(data)


SCENARIO = near_scenario()


def source(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u_e high within ~15 km of the detector (with a heading term, so averaging over headings matters),
    NaN in a thin band of goal distance; u_a rising toward the goal. Elementwise on the rows."""
    o = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
    d_detector, d_goal = o[:, 5] * 100.0, o[:, 2] * 100.0  # km
    u_e = 4.0 * np.exp(-((d_detector / 11.0) ** 2)) + 0.3 * o[:, 0] + 0.1 * np.sin(d_goal)
    u_e[(d_goal > 20.0) & (d_goal < 20.6)] = np.nan
    return u_e, 1.0 + 1.2 * np.exp(-((d_goal / 12.0) ** 2))


def candidates(obs: np.ndarray, actions: np.ndarray):
    """Risk best toward the goal; a candidate's u_e grows with its turn (some pass, some do not)."""
    o = np.asarray(obs, dtype=np.float64)
    goal = np.clip(np.degrees(np.arctan2(o[:, 3], o[:, 4])) / 20.0, -1.0, 1.0)
    a = np.asarray(actions, dtype=np.float64)[:, 0]
    u_e, u_a = source(obs)
    return -((a - goal) ** 2), u_e + 1.5 * a**2, u_a


def to_goal(obs: np.ndarray) -> np.ndarray:
    o = np.asarray(obs, dtype=np.float64)
    return np.clip(np.degrees(np.arctan2(o[:, 3], o[:, 4])) / 20.0, -1.0, 1.0).astype(np.float32)[:, None]


class Source:
    """`source` with the agent source's `candidates`, counting its calls and rows."""

    def __init__(self) -> None:
        self.calls, self.rows = 0, 0

    def __call__(self, obs):
        self.calls += 1
        self.rows += len(obs)
        return source(obs)

    candidates = staticmethod(candidates)


NORMALISER = Normaliser.from_params("z", {"mean": 0.5, "std": 1.0}, {"mean": 1.0, "std": 1.0})
MONITOR = {"channel": "both", "engage": 1.5, "release": 0.8, "dwell": 2}


def fly_single(env_id, scenario, contingency, seeds, src=None):
    controller = monitored_controller(
        scenario,
        Source() if src is None else src,
        NORMALISER,
        policy=FunctionController(to_goal),
        contingency=contingency,
        **MONITOR,
    )
    env = gym.make(env_id, scenario=scenario)
    try:
        return [fly_episode(env, controller, index=k, seed=s) for k, s in enumerate(seeds)]
    finally:
        env.close()


def assert_same(single, batched):
    for a, b in zip(single, batched, strict=True):
        assert (a.index, a.seed, a.outcome, a.failure, a.decisions) == (
            b.index,
            b.seed,
            b.outcome,
            b.failure,
            b.decisions,
        )
        for name in EPISODE_SERIES:
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None) == (y is None), name
            if x is not None:
                np.testing.assert_array_equal(x, y, err_msg=name)  # NaN where NaN, every other bit equal
        assert sorted(a.reward_terms) == sorted(b.reward_terms)
        for k in a.reward_terms:
            np.testing.assert_array_equal(a.reward_terms[k], b.reward_terms[k], err_msg=k)
        assert repr(a.events) == repr(b.events)  # repr: float fields exactly, NaN values alike


@pytest.mark.parametrize(
    "contingency", ["descend-uncertainty", "confident-action", "baseline", "hold-heading"]
)
def test_each_aircraft_of_the_batch_is_the_single_loop_bit_for_bit(contingency, monkeypatch):
    m = 8
    alone = Source()
    single = fly_single(KINEMATIC_ID, SCENARIO, contingency, range(11, 11 + m), alone)
    env = make_vector_env(KINEMATIC_ID, m, SCENARIO)
    src = Source()
    monkeypatch.setattr(batched_module, "PAD_ROWS", 1)  # count the rows themselves
    try:
        batched = fly_monitored_batch(
            env,
            SCENARIO,
            policy=FunctionController(to_goal),
            source=src,
            normaliser=NORMALISER,
            gate=BatchMonitor(**MONITOR),
            contingency=contingency,
            seed=11,
        )
    finally:
        env.close()
    assert_same(single, batched)
    # The case exercises what it claims: switches both ways, NaN scores, different ends.
    assert len({ep.decisions for ep in batched}) >= 3
    assert "success" in {ep.outcome for ep in batched}
    events = [e for ep in batched for e in ep.events]
    assert {e.to_controller for e in events} >= {"policy"} and len(events) >= m
    assert any(np.isnan(ep.u_e).sum() > 1 for ep in batched)
    lanes = np.concatenate([ep.controller for ep in batched])
    if contingency == "confident-action":
        assert {"confident-action", "descend-uncertainty"} <= set(lanes)  # it falls back too
    # The same rows scored as one aircraft at a time (probe rows that rode in a forward are not scored
    # again), in at most two source calls a decision for all aircraft together.
    assert src.rows == alone.rows
    assert src.calls <= 2 * max(ep.decisions for ep in batched) < alone.calls


def test_the_policy_rows_and_the_probe_rows_share_one_call():
    src = Source()
    obs = np.random.default_rng(0).uniform(-1, 1, (5, 8)).astype(np.float32)
    probes = np.random.default_rng(1).uniform(-1, 1, (64, 8)).astype(np.float32)
    action, u_e, _ = policy_and_scores(FunctionController(to_goal), src, obs, probes)
    assert src.calls == 1 and src.rows == 96 and action.shape == (5, 1)  # 69 padded to 3 x 32
    assert len(u_e) == 69
    np.testing.assert_array_equal(u_e[5:], source(probes)[0])

    class Joint:  # a one-forward inference entry: (agent action, u_e, u_a) for every row
        agent = type("Agent", (), {"action_low": np.float32([-1]), "action_high": np.float32([1])})()

        def policy_and_uncertainty(self, rows):
            return to_goal(rows), *source(rows)

        def __call__(self, rows):
            raise AssertionError("the joint entry serves both")

    policy = FunctionController(to_goal)
    policy.agent = Joint.agent
    joint_action, e, _ = policy_and_scores(policy, Joint(), obs, probes)
    np.testing.assert_array_equal(joint_action, action)
    np.testing.assert_array_equal(e, u_e)


def test_the_policy_alone_batch_keeps_the_scores_and_no_events():
    m = 4
    env = make_vector_env(KINEMATIC_ID, m, SCENARIO)
    try:
        alone = fly_alone_batch(
            env, SCENARIO, FunctionController(to_goal), source=source, normaliser=NORMALISER, seed=3
        )
    finally:
        env.close()
    single = gym.make(KINEMATIC_ID, scenario=SCENARIO)
    for i, ep in enumerate(alone):
        ref = fly_episode(single, FunctionController(to_goal), seed=3 + i)
        np.testing.assert_array_equal(ep.lat_deg, ref.lat_deg)
        assert ep.events is None and set(ep.controller) == {"policy"} and ep.threshold is None
        n = ep.decisions
        assert np.isnan(ep.u_e[-1]) and np.all(np.isfinite(ep.u_a[:n]))
        np.testing.assert_array_equal(ep.u_a_norm[:n], ep.u_a[:n] - 1.0)
    single.close()


def test_a_jsbsim_batch_equals_the_jsbsim_single_loop():
    scenario = near_scenario(decisions=12)
    data = scenario.to_dict()
    data["detectors"][0].update(lat_deg=0.0, lon_deg=2.92)  # uncertain from the start: it switches at once
    scenario = parse_scenario(data)
    single = fly_single(JSBSIM_ID, scenario, "descend-uncertainty", [4, 5])
    env = make_vector_env(JSBSIM_ID, 2, scenario, workers=1, workers_on="inline")
    try:
        batched = fly_monitored_batch(
            env,
            scenario,
            policy=FunctionController(to_goal),
            source=source,
            normaliser=NORMALISER,
            gate=BatchMonitor(**MONITOR),
            seed=4,
        )
    finally:
        env.close()
    assert_same(single, batched)
    assert all(ep.events for ep in batched)


def test_every_arm_starts_from_the_same_states_on_the_same_seed():
    from flightuq.deployment.batched import Arm, fly_arm

    arms = [
        Arm("policy"),
        Arm("baseline"),
        Arm("monitor", engage=1.5, release=0.8, dwell=2),
        Arm("random", rate=0.1, mean_hold=3.0, release=0.8, contingency="confident-action"),
    ]
    flown = []
    for arm in arms:
        env = make_vector_env(KINEMATIC_ID, 3, SCENARIO)
        try:
            flown.append(
                fly_arm(
                    env,
                    SCENARIO,
                    arm,
                    policy=FunctionController(to_goal),
                    source=Source(),
                    normaliser=NORMALISER,
                    seed=40,
                )
            )
        finally:
            env.close()
    for name in ("lat_deg", "lon_deg", "heading_deg"):
        starts = {tuple(float(getattr(ep, name)[0]) for ep in episodes) for episodes in flown}
        assert len(starts) == 1, name
    assert [set(np.concatenate([ep.controller for ep in eps])) for eps in flown[:2]] == [
        {"policy"},
        {"baseline"},
    ]
    assert all(ep.u_e_norm is not None for eps in flown for ep in eps)  # the policy's scores in every arm
    with pytest.raises(ValueError, match="arm kind 'coin'"):
        Arm("coin")
