"""The random-switching control: its rates measured from episodes against hand counts, its flights matching
a target hand-over rate and mean hold within a binomial confidence interval (and missing a hold one
decision too long), its draws paired by episode seed, and bad parameters in one line."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_batched_monitor import NORMALISER, SCENARIO, Source, source, to_goal

from flightuq.controllers.base import FunctionController
from flightuq.deployment import RandomSwitching, fly_monitored_batch, switching_rates
from flightuq.errors import ConfigError
from flightuq.registration import KINEMATIC_ID, make_vector_env
from flightuq.scenario import load_scenario, parse_scenario

Z99 = 2.576  # two-sided 99 % normal quantile


def lane_episode(lane: str):
    """An episode whose decisions were flown as `lane` says (P: the policy, C: the contingency)."""
    from test_episodes import synthetic

    names = ["policy" if c == "P" else "hold-heading" for c in lane]
    return synthetic(len(lane) + 1, controller=[*names, names[-1]])


def test_rates_are_counted_as_the_docstring_defines_them():
    # PCCPPC: hand-overs at 1 and 5; a release at 3; hand-overs possible at 0, 1, 4, 5 (not 3: a release
    # decision; not 2: under the contingency); contingency decisions 1, 2, 5, of which 1 and 2 are followed
    # by another decision. CCCC: one hand-over at 0, never released.
    r = switching_rates([lane_episode("PCCPPC"), lane_episode("CCCC")])
    assert (r.engagements, r.opportunities, r.releases) == (3, 5, 1)
    assert (r.contingency_decisions, r.hold_trials) == (7, 5)
    assert r.rate == 3 / 5 and r.mean_hold == 5 / 1 and r.decisions_per_engagement == 7 / 3
    assert switching_rates([lane_episode("CCCC")]).mean_hold == math.inf
    assert math.isnan(switching_rates([lane_episode("PPP")]).mean_hold)


def fly_control(gate, m=256, decisions=200, seed=0, contingency="hold-heading", scenario=None, src=source):
    if scenario is None:
        data = load_scenario("paper").to_dict()
        data["timing"]["max_decisions"] = decisions  # no episode ends before: every one is truncated
        scenario = parse_scenario(data)
    env = make_vector_env(KINEMATIC_ID, m, scenario)
    try:
        return fly_monitored_batch(
            env,
            scenario,
            policy=FunctionController(to_goal),
            source=src,
            normaliser=NORMALISER,
            gate=gate,
            contingency=contingency,
            seed=seed,
        )
    finally:
        env.close()


def intervals(r):
    """99 % intervals of the rate (binomial over the decisions where a hand-over could happen) and of the
    mean hold (1 / q, q binomial over the contingency decisions followed by another: release or not)."""
    p, q = r.rate, r.releases / r.hold_trials
    dp, dq = Z99 * math.sqrt(p * (1 - p) / r.opportunities), Z99 * math.sqrt(q * (1 - q) / r.hold_trials)
    return (p - dp, p + dp), (1 / (q + dq), 1 / (q - dq))


def test_the_control_hands_over_and_holds_as_often_as_asked():
    rate, hold = 0.05, 4.0
    measured = switching_rates(fly_control(RandomSwitching(rate, hold)))
    (p_lo, p_hi), (m_lo, m_hi) = intervals(measured)
    assert measured.engagements > 1500  # enough for intervals of a few percent
    assert p_lo <= rate <= p_hi and m_lo <= hold <= m_hi
    assert m_hi - m_lo < 0.6 and p_hi - p_lo < 0.008
    # The same intervals catch a control held one decision too long, or handing over a fifth too often.
    (_, _), (m_lo, m_hi) = intervals(switching_rates(fly_control(RandomSwitching(rate, hold + 1))))
    assert not m_lo <= hold <= m_hi
    (p_lo, p_hi), _ = intervals(switching_rates(fly_control(RandomSwitching(rate * 1.2, hold))))
    assert not p_lo <= rate <= p_hi


def test_the_draws_follow_the_episode_seed_whatever_the_batch():
    gate = RandomSwitching(0.1, 3.0)
    four, eight = fly_control(gate, m=4, decisions=60, seed=9), fly_control(gate, m=8, decisions=60, seed=9)
    for a, b in zip(four, eight[:4], strict=False):
        assert list(a.controller) == list(b.controller) and a.seed == b.seed
    longer = fly_control(gate, m=4, decisions=90, seed=9)  # nor on the decision limit
    assert all(list(a.controller[:60]) == list(b.controller[:60]) for a, b in zip(four, longer, strict=True))
    other = fly_control(gate, m=4, decisions=60, seed=13)
    assert [list(e.controller) for e in other] != [list(e.controller) for e in four]
    assert all(
        e.reason.startswith("random switching") and math.isnan(e.values["threshold"])
        for ep in four
        for e in ep.events
    )


def test_the_control_flies_any_contingency_and_a_monitored_arm_s_rates():
    for contingency in ("descend-uncertainty", "confident-action", "baseline"):
        gate = RandomSwitching(0.2, 2.0, channel="both", release=0.8)
        episodes = fly_control(gate, m=4, scenario=SCENARIO, contingency=contingency, src=Source())
        assert any(ep.events for ep in episodes)
        lanes = set(np.concatenate([ep.controller for ep in episodes]))
        assert lanes - {"policy"} <= {"descend-uncertainty", "confident-action", "baseline"}
    with pytest.raises(ValueError, match="confident-action: needs a finite release"):
        fly_control(
            RandomSwitching(0.2, 2.0), m=2, scenario=SCENARIO, contingency="confident-action", src=Source()
        )
    like = RandomSwitching.like(switching_rates([lane_episode("PCCPPC")]), release=0.5)
    assert (like.rate, like.mean_hold, like.release) == (0.5, 2.0, 0.5)
    # An arm that never handed over (no hold measured) and one that never handed back (a hold to the end).
    calm = RandomSwitching.like(switching_rates([lane_episode("PPPP")]))
    assert (calm.rate, calm.mean_hold) == (0.0, 1.0)
    stuck = RandomSwitching.like(switching_rates([lane_episode("PPCCC")]))
    assert stuck.rate == pytest.approx(1 / 3) and stuck.mean_hold == math.inf


@pytest.mark.parametrize(
    "rate, hold, message",
    [
        (1.5, 2.0, "rate 1.5: must be a probability"),
        (0.1, 0.5, "mean hold 0.5: must be >= 1"),
        (0.1, math.nan, "mean hold nan"),
    ],
)
def test_bad_parameters_are_one_line(rate, hold, message):
    with pytest.raises(ConfigError, match=message):
        RandomSwitching(rate, hold)
