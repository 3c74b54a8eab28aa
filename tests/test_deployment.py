"""The deployment monitor without torch: normalisation against direct formulas, the normalisation file,
the hysteresis state machine on synthetic score traces, reading the position from an observation,
descend-uncertainty on a field with a known minimum, and the switching controller in the episode loop."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy import special, stats

from flightuq.controllers.base import HoldHeading, StatelessController
from flightuq.deployment import (
    DescendUncertainty,
    Locator,
    Monitor,
    NormalisationFile,
    Normaliser,
    buffer_stats,
    check_thresholds,
    field_range,
    heading_averaged_field,
    monitored_controller,
)
from flightuq.deployment.normalisation_file import scenario_key
from flightuq.episodes.loop import fly_episode
from flightuq.errors import ConfigError
from flightuq.geodesy import inverse
from flightuq.registration import KINEMATIC_ID
from flightuq.scenario import load_scenario, parse_scenario
from flightuq.task.observation import Observer

PAPER = load_scenario("paper")


def short(scenario=PAPER, decisions: int = 120):
    data = scenario.to_dict()
    data["timing"]["max_decisions"] = decisions
    return parse_scenario(data)


# -- normalisation ------------------------------------------------------------------------------------


def test_buffer_stats_are_the_sample_moments_and_the_gamma_likelihood_optimum():
    u = np.random.default_rng(0).gamma(2.0, 0.5, 5000)
    s = buffer_stats(u)
    assert s["mean"] == pytest.approx(u.mean()) and s["std"] == pytest.approx(u.std())
    assert (s["min"], s["max"], s["count"]) == (u.min(), u.max(), 5000)
    k, theta = s["gamma_shape"], s["gamma_scale"]
    # The Gamma MLE with location 0: log k - digamma(k) = log mean - mean log u, and theta = mean / k.
    assert math.log(k) - special.digamma(k) == pytest.approx(math.log(u.mean()) - np.log(u).mean(), rel=1e-4)
    assert theta == pytest.approx(u.mean() / k, rel=1e-4)
    assert k == pytest.approx(2.0, rel=0.06) and theta == pytest.approx(0.5, rel=0.06)


def test_scores_follow_each_scale():
    u_e = np.array([0.01, 0.2, 1.0, 4.0])
    u_a = np.array([1.0, 2.0, 3.0, 9.0])
    se, sa = buffer_stats(np.r_[u_e, 0.5]), buffer_stats(np.r_[u_a, 2.5])
    z = Normaliser.from_params("z", se, sa)
    e, a = z.score(u_e, u_a)
    np.testing.assert_allclose(e, (u_e - se["mean"]) / se["std"])
    np.testing.assert_allclose(a, (u_a - sa["mean"]) / sa["std"])
    g = Normaliser.from_params("gamma", se, sa)
    e, _ = g.score(u_e, u_a)
    np.testing.assert_allclose(
        e, stats.gamma.cdf(u_e, se["gamma_shape"], scale=se["gamma_scale"]), rtol=1e-10
    )
    assert g.epistemic.inverse(float(e[2])) == pytest.approx(1.0)
    field = np.array([[0.5, 2.0], [4.0, np.nan]])
    m = Normaliser.from_params("minmax", field_range(field), field_range(field * 10))
    e, a = m.score(np.array([0.5, 4.0, 2.25]), np.array([5.0, 40.0, 60.0]))
    np.testing.assert_allclose(e, [0.0, 1.0, 0.5])
    np.testing.assert_allclose(a, [0.0, 1.0, 55.0 / 35.0])  # beyond the field: above 1


def test_normalisation_file_is_computed_once_and_recomputed_when_stale(tmp_path):
    model, buffer = tmp_path / "model.safetensors", tmp_path / "buffer.npz"
    model.write_bytes(b"weights")
    buffer.write_bytes(b"buffer")
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(200, 8)).astype(np.float32)
    calls = []

    def source(o):
        calls.append(len(o))
        return np.abs(o[:, 0]) + 0.01, o[:, 1] ** 2 + 1.0

    nf = NormalisationFile(tmp_path, model, buffer)
    doc = nf.ensure(source, lambda: obs, step=7)
    assert "missing" in nf.notes[0] and calls == [200]
    saved = json.loads((tmp_path / "normalisation.json").read_text())
    assert saved == doc
    assert saved["epistemic"]["mean"] == pytest.approx(float(np.mean(np.abs(obs[:, 0]) + 0.01)))
    assert saved["aleatoric"]["std"] == pytest.approx(
        float(np.std(obs[:, 1].astype(np.float64) ** 2 + 1.0)), rel=1e-5
    )
    assert saved["computed_from"]["buffer"]["sha256"] == nf.sources["buffer"]["sha256"]
    assert saved["computed_from"]["rows"] == 200 and saved["computed_from"]["step"] == 7

    again = NormalisationFile(tmp_path, model, buffer)
    again.ensure(source, lambda: obs)
    assert calls == [200] and again.notes == []  # fresh: read, not recomputed
    field = heading_averaged_field(source_from_position(0.0, 1.0), PAPER, headings=4)
    again.ensure(source, lambda: obs, scenario=PAPER, field=field)
    entry = json.loads((tmp_path / "normalisation.json").read_text())["minmax"][scenario_key(PAPER)]
    assert entry["epistemic"] == {"min": float(np.nanmin(field.u_e)), "max": float(np.nanmax(field.u_e))}
    minmax = again.normaliser("minmax", PAPER)
    assert minmax.epistemic(float(np.nanmax(field.u_e))) == pytest.approx(1.0)

    buffer.write_bytes(b"buffer, resumed")
    stale = NormalisationFile(tmp_path, model, buffer)
    assert stale.doc is None and "stale" in stale.notes[0]
    stale.ensure(source, lambda: obs[:50])
    assert calls == [200, 50]
    assert json.loads((tmp_path / "normalisation.json").read_text())["minmax"] == {}

    (tmp_path / "normalisation.json").write_text("{not json")
    assert "unreadable" in NormalisationFile(tmp_path, model, buffer).notes[0]


# -- the monitor ---------------------------------------------------------------------------------------


def run_trace(monitor: Monitor, scores, changes=None):
    """Engaged flag per decision; `changes[i] = (engage, release)` is applied before decision i."""
    out = []
    for i, s in enumerate(scores):
        if changes and i in changes:
            monitor.set_threshold(*changes[i])
        out.append(monitor.step(s, -np.inf).engaged)
    return out


def test_monitor_switches_exactly_at_the_crossings_with_hysteresis_and_dwell():
    m = Monitor("epistemic", engage=1.0, release=0.8, dwell=2)
    scores = [0.5, 1.0, 1.01, 0.9, 0.79, 0.85, 0.7, 0.6, 0.5, 1.2]
    # 1.0 is not above 1.0; 0.79 once, then 0.85 >= release restarts the count; 0.7, 0.6 release at 7.
    assert run_trace(m, scores) == [False, False, True, True, True, True, True, False, False, True]
    m.reset()
    assert not m.engaged
    no_hysteresis = Monitor("epistemic", engage=1.0, dwell=1)
    assert run_trace(no_hysteresis, [1.1, 0.99, 1.0, 1.01, 0.5]) == [True, False, False, True, False]


def test_monitor_follows_a_threshold_changed_mid_episode():
    m = Monitor("aleatoric", engage=1.0)
    verdicts = []
    for i in range(8):
        if i == 3:
            m.set_threshold(0.5)
        if i == 6:
            m.set_threshold(0.9)
        verdicts.append(m.step(-np.inf, 0.7))
    assert [v.engaged for v in verdicts] == [False] * 3 + [True] * 3 + [False] * 2
    assert [v.engage for v in verdicts] == [1.0] * 3 + [0.5] * 3 + [0.9] * 2
    assert [i for i, v in enumerate(verdicts) if v.switched] == [3, 6]
    banded = Monitor("epistemic", engage=1.0, release=0.8)
    banded.set_threshold(2.0)  # the band keeps its width
    assert (banded.engage, banded.release) == (2.0, pytest.approx(1.8))


def test_both_watches_the_larger_score_and_nan_engages():
    m = Monitor("both", engage=1.0)
    v = m.step(0.2, 1.5)
    assert (
        v.engaged
        and v.channel == "aleatoric"
        and v.score == 1.5
        and "aleatoric score 1.5 > threshold 1" in v.reason
    )
    m.reset()
    assert m.step(float("nan"), 0.1).engaged


@pytest.mark.parametrize(
    ("method", "engage", "release", "message"),
    [
        ("z", 0.0, None, "--threshold 0.0: must be a finite number > 0"),
        ("z", float("nan"), None, "--threshold nan: must be a finite number > 0"),
        ("z", -1.0, None, "--threshold -1.0: must be a finite number > 0"),
        ("gamma", 1.0, None, "--threshold 1.0: a Gamma CDF score is below 1"),
        ("z", 1.0, 1.5, "--release 1.5: must be <= the threshold (1.0)"),
        ("z", 1.0, float("nan"), "--release nan: must be a finite number"),
        ("minmax", 0.6, 0.0, "--release 0.0: minmax scores are >= 0"),
    ],
)
def test_bad_thresholds_name_the_option(method, engage, release, message):
    with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        check_thresholds(method, engage, release)


def test_z_release_may_be_negative_and_defaults_to_half_the_threshold():
    assert check_thresholds("z", 1.0, -0.5) == (1.0, -0.5)
    assert check_thresholds("minmax", 0.6, None) == (0.6, 0.3)


# -- position and descend-uncertainty ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper", "gauntlet"])
def test_the_position_read_from_an_observation_is_where_it_was_observed(name):
    scenario = load_scenario(name)
    rng = np.random.default_rng(2)
    lat, lon, hdg = rng.uniform(-3, 3, 50), rng.uniform(-1, 4, 50), rng.uniform(-180, 180, 50)
    obs = Observer(scenario).observe(lat, lon, hdg)
    locate = Locator(scenario)
    for i in range(50):
        la, lo, h = locate(obs[i])
        assert inverse(la, lo, lat[i], lon[i])[0] < 0.1  # metres (float32 observation)
        assert abs((h - hdg[i] + 180) % 360 - 180) < 1e-4


def source_from_position(lat0: float, lon0: float, scenario=PAPER):
    """u_e = (distance to (lat0, lon0) / 10 km)^2, its minimum there; u_a = 1 everywhere."""
    locate = Locator(scenario)

    def source(obs):
        obs = np.atleast_2d(obs)
        points = np.array([locate(o)[:2] for o in obs])
        d, _ = inverse(points[:, 0], points[:, 1], np.full(len(obs), lat0), np.full(len(obs), lon0))
        return (np.asarray(d) / 10_000.0) ** 2, np.ones(len(obs))

    return source


def z_normaliser(mean=1.0, std=1.0):
    stats_ = {"mean": mean, "std": std}
    return Normaliser.from_params("z", stats_, {"mean": 1.0, "std": 1.0})


def test_descend_uncertainty_lowers_the_score_along_its_path_to_the_known_minimum():
    target = (0.3, 2.5)  # 65 km from the start at (0, 3)
    source = source_from_position(*target)
    descend = DescendUncertainty(PAPER, source, z_normaliser(), "epistemic")
    env = gym.make(KINEMATIC_ID, scenario=short(decisions=110))
    try:
        episode = fly_episode(env, descend, seed=3)
    finally:
        env.close()
    d, _ = inverse(
        episode.lat_deg, episode.lon_deg, np.full(len(episode), target[0]), np.full(len(episode), target[1])
    )
    d = np.asarray(d)
    arrived = int(np.argmax(d < 3000.0))
    assert d[arrived] < 3000.0 and arrived < 90  # about 65 decisions of 1 km, plus the initial turn
    # Once it has turned toward the minimum (at most 180 deg at 20 deg a decision, plus the turn lag), every
    # decision lowers the score until it is there.
    assert np.all(np.diff(d[12 : arrived + 1]) < 0)
    assert d[arrived:].max() < 8000.0  # then it circles the minimum (turn radius ~3 km)
    assert set(episode.controller) == {"descend-uncertainty"}


def test_descent_direction_is_the_negative_gradient():
    target = (0.0, 2.0)
    descend = DescendUncertainty(PAPER, source_from_position(*target), z_normaliser(), "epistemic")
    # Due east of the minimum the descent is due west; north of it, due south.
    assert descend.descent_azimuth(0.0, 2.3) == pytest.approx(-90.0, abs=0.5)
    assert descend.descent_azimuth(0.2, 2.0) == pytest.approx(180.0, abs=0.5) or descend.descent_azimuth(
        0.2, 2.0
    ) == pytest.approx(-180.0, abs=0.5)
    g_north, g_east = descend.gradient  # u = (d / 10 km)^2: |du/dd| = 2 d / 1e8 per metre
    d = inverse(0.2, 2.0, *target)[0]
    assert math.hypot(g_north, g_east) == pytest.approx(2 * d / 1e8, rel=1e-3)


class FlyWest(StatelessController):
    """Turn toward the goal direction (the observation's goal bearing), a policy that never hesitates."""

    name = "policy"

    def act(self, obs):
        return np.array([np.clip(math.degrees(math.atan2(obs[3], obs[4])) / 20.0, -1, 1)], np.float32)


def test_switching_controller_in_the_loop_records_events_series_and_tells_the_operator():
    # u_e is low only within ~12 km of (0.4, 2.0): flying west from (0, 3), the monitor hands over at
    # once (high score), the contingency descends toward the minimum, and the policy gets it back there.
    source = source_from_position(0.4, 2.0)
    seen = []
    controller = monitored_controller(
        PAPER,
        source,
        z_normaliser(mean=0.0, std=1.0),
        policy=FlyWest(),
        channel="epistemic",
        engage=2.0,
        release=1.5,
        dwell=2,
        on_switch=[seen.append],
    )
    env = gym.make(KINEMATIC_ID, scenario=short(decisions=200))
    try:
        episode = fly_episode(env, controller, seed=0)
    finally:
        env.close()
    n = episode.decisions
    score = episode.u_e_norm[:n]
    names = episode.controller[:n]
    assert names[0] == "descend-uncertainty" and "policy" in names
    np.testing.assert_allclose(episode.u_e_norm[:n], episode.u_e[:n])  # z with mean 0, std 1
    assert np.all(episode.threshold[:n] == 2.0) and np.isnan(episode.threshold[-1])
    events = episode.events
    assert [e.step for e in events] == [e.step for e in seen] and len(events) >= 2
    first = events[0]
    assert (first.step, first.from_controller, first.to_controller) == (0, "policy", "descend-uncertainty")
    assert first.values["u_e"] == pytest.approx(episode.u_e[0]) and first.values["threshold"] == 2.0
    back = events[1]
    assert back.to_controller == "policy" and score[back.step] < 1.5 and score[back.step - 1] < 1.5
    # The operator's copy is placed from the observation; the episode's from the simulator: the same place.
    assert inverse(back.lat_deg, back.lon_deg, seen[1].lat_deg, seen[1].lon_deg)[0] < 1.0
    assert back.sim_time_s == seen[1].sim_time_s == back.step * PAPER.timing.decision_interval_s
    # Every change of controller is an event, and only those.
    changes = [i for i in range(1, n) if names[i] != names[i - 1]]
    assert changes == [e.step for e in events[1:]]


def test_confident_action_takes_the_best_risk_among_confident_candidates_else_falls_back():
    from flightuq.deployment import ConfidentAction

    risk = np.array([1.0, 5.0, 2.0, 9.0, 3.0])  # per candidate a = -1, -0.5, 0, 0.5, 1
    u_e = np.array([0.1, 0.2, 0.3, 2.0, 0.4])  # the best risk (0.5) is not confident

    def candidates(obs, actions):
        assert len(obs) == len(actions) == 5 and np.all(obs == obs[0])
        return risk, u_e * scale[0], np.zeros(5)

    scale = [1.0]
    monitor = Monitor("epistemic", engage=1.0, release=0.5)
    fallback = DescendUncertainty(PAPER, source_from_position(0.0, 2.0), z_normaliser(0.0, 1.0), "epistemic")
    chooser = ConfidentAction(candidates, z_normaliser(0.0, 1.0), monitor, fallback, k=5)
    obs = Observer(PAPER).observe(0.0, 3.0, -90.0)[0]
    assert chooser.act(obs)[0] == -0.5 and chooser.decided_by() == "confident-action" and chooser.allowed == 4
    monitor.set_threshold(1.0, 0.15)  # now only a = -1 is under release
    assert chooser.act(obs)[0] == -1.0 and chooser.allowed == 1
    scale[0] = 10.0  # none is: descend-uncertainty (due west of (0, 3) is the minimum: straight on)
    action = chooser.act(obs)
    assert chooser.decided_by() == "descend-uncertainty" and chooser.allowed == 0
    assert action[0] == pytest.approx(0.0, abs=0.02)
    # Falling back, it asks for the fallback's rows in the monitor's batch, and acts on their values.
    rows = chooser.query_rows(obs)
    assert rows.shape == (32, obs.size)
    np.testing.assert_array_equal(chooser.act_from(obs, *fallback.source(rows)), action)
    scale[0] = 1.0
    chooser.act(obs)
    assert chooser.query_rows(obs) is None  # confident again: no rows wanted


def test_hold_heading_and_baseline_contingencies_by_name():
    source = source_from_position(0.4, 2.0)
    for name, expected in (("hold-heading", "hold-heading"), ("baseline", "baseline")):
        c = monitored_controller(
            PAPER,
            source,
            z_normaliser(),
            policy=HoldHeading(),
            channel="epistemic",
            engage=1.0,
            contingency=name,
        )
        obs = Observer(PAPER).observe(0.0, 3.0, -90.0)[0]
        c.act(obs)
        assert c.decided_by() == expected and c.pop_events()[0].to_controller == expected
        assert c.pop_events() == []


def test_an_operator_can_raise_the_threshold_during_an_episode():
    source = source_from_position(0.4, 2.0)
    controller = monitored_controller(
        PAPER, source, z_normaliser(mean=0.0), policy=FlyWest(), channel="epistemic", engage=2.0
    )
    # The operator, told of the first hand-over, raises the threshold above every score on this route.
    controller.on_switch.append(
        lambda e: controller.set_threshold(1e6) if e.to_controller != "policy" else None
    )
    env = gym.make(KINEMATIC_ID, scenario=short(decisions=40))
    try:
        episode = fly_episode(env, controller, seed=0)
    finally:
        env.close()
    assert list(episode.controller[:3]) == ["descend-uncertainty", "policy", "policy"]
    assert episode.threshold[0] == 2.0 and episode.threshold[1] == 1e6
    assert [e.to_controller for e in episode.events] == ["descend-uncertainty", "policy"]


def test_the_deploy_options_are_checked_before_any_file_is_read(tmp_path):
    from flightuq.workflows.deploy import DeployOptions, check_options

    bad = [
        ({"channel": "loud"}, "--channel loud: must be one of epistemic, aleatoric, both"),
        ({"normalise": "log"}, "--normalise log: must be one of z, gamma, minmax"),
        ({"contingency": "pray"}, "--contingency pray: must be one of descend-uncertainty, confident-action"),
        ({"threshold": float("nan")}, "--threshold nan"),
        ({"threshold": 0.5, "release": 0.7}, "--release 0.7: must be <= the threshold"),
        ({"dwell": 0}, "--dwell 0: must be an integer >= 1"),
        ({"episodes": 0}, "--episodes 0: must be at least 1"),
    ]
    for change, message in bad:
        with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(")):
            check_options(DeployOptions(run=tmp_path / "nowhere", **change))
    assert check_options(DeployOptions(run=Path("x"), normalise="minmax")) == (0.6, 0.3)
    assert check_options(DeployOptions(run=Path("x"), normalise="gamma")) == (0.841, 0.4205)


def test_a_user_contingency_registered_by_name(monkeypatch):
    from flightuq.deployment import contingencies

    monkeypatch.setattr(contingencies, "CONTINGENCIES", dict(contingencies.CONTINGENCIES))

    class TurnLeft(StatelessController):
        name = "turn-left"

        def act(self, obs):
            return np.array([-1.0], np.float32)

    contingencies.register_contingency("turn-left", lambda ctx: TurnLeft())
    controller = monitored_controller(
        PAPER,
        source_from_position(0.4, 2.0),
        z_normaliser(),
        policy=FlyWest(),
        channel="epistemic",
        engage=1.0,
        contingency="turn-left",
    )
    obs = Observer(PAPER).observe(0.0, 3.0, -90.0)[0]
    assert controller.act(obs)[0] == -1.0 and controller.decided_by() == "turn-left"
    with pytest.raises(ConfigError, match=r"--contingency nope: must be one of .*turn-left"):
        contingencies.check_contingency("nope")


def test_the_agent_source_leaves_the_shared_critic_as_loaded():
    """Deployment scores with float32 critics through a view of the agent's critic, not by changing it."""
    import copy
    from types import SimpleNamespace

    import torch

    from flightuq.agent.config import AgentConfig
    from flightuq.agent.sac import EnsembleSAC
    from flightuq.deployment.sources import AgentSource

    sac = EnsembleSAC(8, 1, AgentConfig(hidden_sizes=(16, 16), ensemble_size=3))
    sac.critic.hidden_matmul_dtype = torch.bfloat16
    before = copy.deepcopy(sac.critic.state_dict())
    # the parts of a TrainedAgent the source reads
    agent = SimpleNamespace(agent=sac, config=SimpleNamespace(agent=AgentConfig()), uncertainty_at=None)
    source = AgentSource(agent)
    assert sac.critic.hidden_matmul_dtype is torch.bfloat16  # untouched
    assert not source.inference.backend.bfloat16  # the source's own matmul type
    source(np.zeros((2, 8), np.float32))
    assert all(torch.equal(before[k], v) for k, v in sac.critic.state_dict().items())
