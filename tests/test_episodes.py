"""The episode layer: the `Episode` record, the single-env and batched loops, summaries, controllers."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from flightuq.controllers import BaselineController, HoldHeading, load_controller
from flightuq.controllers.base import FunctionController
from flightuq.envs.info_keys import WEATHER_INFO_KEYS
from flightuq.episodes.batched import fly_batch
from flightuq.episodes.episode import EPISODE_SERIES, Episode, SwitchEvent
from flightuq.episodes.loop import fly_episode
from flightuq.episodes.summary import outcome_table, summarize
from flightuq.errors import ConfigError
from flightuq.registration import KINEMATIC_ID, make_vector_env
from flightuq.scenario import Wind, load_scenario

PAPER = load_scenario("paper")
# A wind drawn per episode (speed and direction): episodes of one batch fly different winds.
RANDOM_WIND = dataclasses.replace(PAPER, wind=Wind((5.0, 20.0), (180.0, 300.0)))
STORM = load_scenario("paper-storm")  # turbulence across the route: some episodes end in an upset


def synthetic(n: int, *, outcome: str = "success", controller=None, **extra) -> Episode:
    """n states with easy numbers: reward 1 per decision, nearest detector 50 km down to 20 km."""
    zeros = np.zeros(n)
    return Episode(
        step=np.arange(n),
        sim_time_s=20.0 * np.arange(n),
        lat_deg=np.linspace(0.0, 0.1, n),
        lon_deg=np.linspace(3.0, 0.0, n),
        heading_deg=np.full(n, -90.0),
        altitude_m=zeros + 1524.0,
        airspeed_mps=zeros + 50.0,
        p_d=zeros,
        reward=np.r_[0.0, np.ones(n - 1)],
        controller=np.full(n, "policy") if controller is None else controller,
        nearest_detector_m=np.linspace(50e3, 20e3, n),
        outcome=outcome,
        **extra,
    )


@pytest.mark.parametrize("scenario", [PAPER, RANDOM_WIND, STORM], ids=["still-air", "random-wind", "storm"])
def test_single_and_batched_loops_fly_the_same_episodes(scenario):
    env = gym.make(KINEMATIC_ID, scenario=scenario)
    controller = BaselineController(scenario)
    single = [fly_episode(env, controller, index=i, seed=7 + i) for i in range(4)]
    vector = make_vector_env(KINEMATIC_ID, 4, scenario)
    batched = fly_batch(vector, controller, seed=7)
    for a, b in zip(single, batched, strict=True):
        assert (a.index, a.seed, a.outcome, a.decisions) == (b.index, b.seed, b.outcome, b.decisions)
        assert a.failure == b.failure and (a.failure is not None) == (a.outcome == "failure")
        for name in (
            "step",
            "lat_deg",
            "lon_deg",
            "heading_deg",
            "p_d",
            "nearest_detector_m",
            "reward",
            "action",
            *WEATHER_INFO_KEYS,
        ):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert b.turbulence_level.dtype == np.int64
        assert set(a.controller) == set(b.controller) == {"baseline"}
        assert sorted(a.reward_terms) == sorted(b.reward_terms)
    assert any(ep.failure == "turbulence-upset" for ep in single) == (scenario is STORM)
    if scenario is RANDOM_WIND and "wind_north_mps" in env.reset(seed=7)[1]:
        # The env flies the wind: one drawn per episode, constant within it.
        winds = {ep.wind_mps for ep in single}
        assert len(winds) == 4
        for ep in single:
            assert len(set(ep.wind_north_mps)) == len(set(ep.wind_east_mps)) == 1
            assert 5.0 - 1e-9 <= np.hypot(*ep.wind_mps) <= 20.0 + 1e-9


class WeatherInfo(gym.Wrapper):
    """Rewrites the weather keys of `info`: removes them (an env without weather), or reports made-up
    ones (track 5 deg right of the heading, level = decision % 3, a fixed wind)."""

    def __init__(self, env: gym.Env, *, made_up: bool) -> None:
        super().__init__(env)
        self.made_up = made_up
        self.k = 0

    def _info(self, info: dict) -> dict:
        info = {k: v for k, v in info.items() if k not in WEATHER_INFO_KEYS}
        if self.made_up:
            info |= {
                "track_deg": info["heading_deg"] + 5.0,
                "drift_deg": 5.0,
                "turbulence_level": self.k % 3,
                "wind_north_mps": -3.0,
                "wind_east_mps": 4.0,
            }
        return info

    def reset(self, **kwargs):
        self.k = 0
        obs, info = self.env.reset(**kwargs)
        return obs, self._info(info)

    def step(self, action):
        self.k += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._info(info)


def test_the_loop_keeps_the_weather_from_info_and_still_air_where_it_has_none():
    still = fly_episode(
        WeatherInfo(gym.make(KINEMATIC_ID, scenario=PAPER), made_up=False), HoldHeading(), seed=2
    )
    np.testing.assert_array_equal(still.track_deg, still.heading_deg)
    for name in ("drift_deg", "turbulence_level", "wind_north_mps", "wind_east_mps"):
        np.testing.assert_array_equal(getattr(still, name), np.zeros(len(still)), err_msg=name)
    assert still.wind_mps == (0.0, 0.0)

    env = WeatherInfo(gym.make(KINEMATIC_ID, scenario=PAPER), made_up=True)
    ep = fly_episode(env, HoldHeading(), seed=2)
    np.testing.assert_array_equal(ep.track_deg, ep.heading_deg + 5.0)
    np.testing.assert_array_equal(ep.drift_deg, np.full(len(ep), 5.0))
    np.testing.assert_array_equal(ep.turbulence_level, np.arange(len(ep)) % 3)
    assert ep.wind_mps == (-3.0, 4.0)
    # Synthetic episodes carry no weather: still air too.
    assert synthetic(3).wind_mps == (0.0, 0.0) and synthetic(3).track_deg is None


def test_episode_arrays_are_states_and_the_final_state():
    env = gym.make(KINEMATIC_ID, scenario=PAPER)
    ep = fly_episode(env, BaselineController(PAPER), seed=3)
    assert len(ep) == ep.decisions + 1 and ep.step[-1] == ep.decisions
    assert np.isnan(ep.action[-1]) and not np.isnan(ep.action[:-1]).any()
    assert ep.actions.shape == (ep.decisions,)
    assert ep.reward[0] == 0.0 and ep.episode_return == pytest.approx(ep.reward.sum())
    assert ep.closest_approach_m == ep.nearest_detector_m.min()
    np.testing.assert_allclose(ep.sim_time_s, ep.step * PAPER.timing.decision_interval_s)
    if ep.reward_terms:  # per-term rewards sum to the reward
        np.testing.assert_allclose(sum(ep.reward_terms.values()), ep.reward, rtol=0, atol=1e-9)


def test_episode_checks_its_arrays():
    with pytest.raises(ValueError, match=r"Episode.p_d: length 4, expected 5 \(len\(step\)\)"):
        Episode(**{**_columns(synthetic(5)), "p_d": np.zeros(4)})
    with pytest.raises(ValueError, match=r"Episode.reward_terms\['heading'\]: shape \(3,\), expected \(5,\)"):
        synthetic(5, reward_terms={"heading": np.zeros(3)})
    with pytest.raises(ValueError, match="'u_e' is given on some rows only"):
        rows = [
            {k: 0.0 for k in ("step", "sim_time_s", "lat_deg", "lon_deg", "heading_deg")} for _ in range(2)
        ]
        for r in rows:
            r.update(altitude_m=0.0, airspeed_mps=0.0, p_d=0.0, reward=0.0, controller="policy")
        rows[0]["u_e"] = 1.0
        Episode.from_rows(rows)


def _columns(ep: Episode) -> dict:
    return {name: getattr(ep, name) for name in EPISODE_SERIES if getattr(ep, name) is not None}


def test_switch_events_are_derived_from_controller_changes_with_position_and_values():
    names = np.array(["policy"] * 3 + ["descend-uncertainty"] * 4 + ["policy"] * 3)
    ep = synthetic(10, controller=names, u_e=np.arange(10.0), threshold=np.full(10, 0.6))
    events = ep.switch_events()
    assert [(e.step, e.from_controller, e.to_controller) for e in events] == [
        (3, "policy", "descend-uncertainty"),
        (7, "descend-uncertainty", "policy"),
    ]
    assert events[0].values == {"u_e": 3.0, "threshold": 0.6}
    assert events[0].lat_deg == ep.lat_deg[3] and events[1].sim_time_s == 140.0
    assert ep.decisions_by_controller() == {"policy": 5, "descend-uncertainty": 4}  # 9 decisions
    assert (
        events[0].describe()
        == "decision 3 at 0.033°, 2.000°: policy -> descend-uncertainty (u_e=3, threshold=0.6)"
    )


def test_summary_numbers_follow_their_formulas():
    a = synthetic(5, u_e=np.array([1.0, 2.0, 3.0, 4.0, 99.0]), u_a=np.ones(5))
    b = synthetic(3, outcome="detected", u_e=np.array([5.0, 6.0, 99.0]), u_a=np.ones(3))
    s = summarize([a, b])
    assert s["episodes"] == 2 and s["success_rate"] == 0.5 and s["detection_rate"] == 0.5
    assert s["mean_return"] == pytest.approx((4.0 + 2.0) / 2) and s["std_return"] == pytest.approx(1.0)
    assert s["mean_decisions"] == 3.0
    assert s["mean_closest_approach_m"] == pytest.approx(20e3) and s["min_closest_approach_m"] == 20e3
    assert s["mean_u_e"] == pytest.approx(np.mean([1, 2, 3, 4, 5, 6]))  # decisions only, not final states
    table = outcome_table([a, b])
    assert "| 1 |" not in table.splitlines()[2] and "success 50%, detected 50%" in table
    assert "mean_u_e" not in summarize([synthetic(3)])


class Switcher:
    """A stateful controller: hold heading for 2 decisions, then baseline, reporting one switch."""

    name = "switcher"
    batchable = False

    def __init__(self) -> None:
        self.seeds: list = []
        self.k = 0
        self.inner = BaselineController(PAPER)
        self.pending: list[SwitchEvent] = []

    def reset(self, seed=None) -> None:
        self.seeds.append(seed)
        self.k = 0

    def act(self, obs):
        self.k += 1
        if self.k == 3:
            self.pending.append(
                SwitchEvent(-1, -1.0, "hold-heading", "baseline", {"score": 2.5}, reason="test")
            )
        return np.zeros(1, np.float32) if self.k <= 2 else self.inner.act(obs)

    def decided_by(self) -> str:
        return "hold-heading" if self.k <= 2 else "baseline"

    def telemetry(self) -> dict:
        return {"threshold": 1.0 + self.k}

    def pop_events(self) -> list:
        out, self.pending = self.pending, []
        return out


def test_the_loop_keeps_who_decided_the_controllers_events_and_telemetry():
    env = gym.make(KINEMATIC_ID, scenario=PAPER)
    ctl = Switcher()
    ep = fly_episode(env, ctl, seed=11, index=2)
    assert ctl.seeds == [11] and ep.seed == 11 and ep.index == 2
    assert list(ep.controller[:4]) == ["hold-heading", "hold-heading", "baseline", "baseline"]
    assert ep.action[0] == 0.0 and ep.action[1] == 0.0
    (event,) = ep.events
    assert (event.step, event.from_controller, event.to_controller) == (2, "hold-heading", "baseline")
    assert event.lat_deg == ep.lat_deg[2] and event.sim_time_s == ep.sim_time_s[2]  # placed by the loop
    np.testing.assert_array_equal(ep.threshold[:3], [2.0, 3.0, 4.0])
    assert np.isnan(ep.threshold[-1])  # no decision at the final state
    assert ep.summary()["switches"][0]["reason"] == "test"
    with pytest.raises(ValueError, match="keeps per-episode state"):
        fly_batch(make_vector_env(KINEMATIC_ID, 2, PAPER), ctl)


def test_uncertainty_series_come_from_the_controller_at_its_own_actions():
    def fake_uncertainty(obs, action):
        return obs[:, 0] + 10.0 * action[:, 0], np.ones(len(obs))

    policy = BaselineController(PAPER).act
    ctl = FunctionController(policy, uncertainty=fake_uncertainty)
    ep = fly_episode(gym.make(KINEMATIC_ID, scenario=PAPER), ctl, seed=5)
    assert ep.u_e is not None and len(ep.u_e) == len(ep)
    # obs[0] is sin(heading) and the policy's action at each state is the action it took there.
    np.testing.assert_allclose(
        ep.u_e[:-1] - 10.0 * ep.action[:-1], np.sin(np.radians(ep.heading_deg[:-1])), atol=1e-5
    )


def test_load_controller_by_name_and_its_errors(tmp_path):
    assert isinstance(load_controller("baseline", PAPER), BaselineController)
    hold = load_controller("hold-heading", PAPER)
    assert isinstance(hold, HoldHeading) and hold.act(np.zeros((3, 8))).shape == (3, 1)
    with pytest.raises(
        ConfigError, match=r"--controller nope: not one of baseline, hold-heading and no such run"
    ):
        load_controller("nope", PAPER)
