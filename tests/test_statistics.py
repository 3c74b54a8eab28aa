"""Study statistics against closed forms: the hierarchical bootstrap's CI, AUROC with ties, the verdicts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from flightuq.errors import ConfigError
from flightuq.study.statistics import (
    ABOVE,
    BELOW,
    STRADDLES,
    Interval,
    auroc,
    auroc_interval,
    check_alpha,
    ci_verdict,
    hierarchical_bootstrap,
    paired_difference,
)


def test_one_agents_bootstrap_ci_is_the_normal_mean_plus_minus_1_96_standard_errors():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=400)
    ci = hierarchical_bootstrap([x], replicates=4000, seed=2)
    half = 1.96 * x.std() / math.sqrt(len(x))
    assert ci.estimate == pytest.approx(x.mean())
    assert ci.low == pytest.approx(x.mean() - half, abs=0.15 * half)
    assert ci.high == pytest.approx(x.mean() + half, abs=0.15 * half)
    assert (ci.agents, ci.n) == (1, 400)


def test_between_agent_spread_widens_the_ci_to_the_agents_standard_error():
    """Agents differ by N(0, 1) offsets and episodes are constant within an agent: all the uncertainty is
    between agents, so the CI is the agent means' +- 1.96 sd / sqrt(A) (a pooled-episode bootstrap would be
    far narrower)."""
    rng = np.random.default_rng(3)
    offsets = rng.normal(0.0, 1.0, size=40)
    groups = [np.full(50, o) for o in offsets]
    ci = hierarchical_bootstrap(groups, replicates=4000, seed=4)
    half = 1.96 * offsets.std() / math.sqrt(len(offsets))
    assert ci.high - ci.low == pytest.approx(2 * half, rel=0.15)
    assert ci.estimate == pytest.approx(offsets.mean())


def test_unequal_episode_counts_weigh_each_agent_equally_and_never_draw_the_padding():
    groups = [np.zeros(3), np.ones(300)]
    ci = hierarchical_bootstrap(groups, replicates=500, seed=0)
    assert ci.estimate == pytest.approx(0.5)
    assert 0.0 <= ci.low <= ci.high <= 1.0  # a drawn NaN pad would make these NaN


def test_paired_difference_is_the_bootstrap_of_per_start_differences_and_refuses_unpaired_arms():
    rng = np.random.default_rng(5)
    control = [rng.random(100) for _ in range(3)]
    treated = [c + 0.25 for c in control]
    ci = paired_difference(treated, control, replicates=300, seed=0)
    assert (ci.estimate, ci.low, ci.high) == pytest.approx((0.25, 0.25, 0.25))
    with pytest.raises(ValueError, match="unpaired"):
        paired_difference([np.zeros(3)], [np.zeros(4)])


def test_the_same_seed_gives_the_same_interval():
    groups = [np.arange(10.0), np.arange(5.0)]
    assert hierarchical_bootstrap(groups, seed=7) == hierarchical_bootstrap(groups, seed=7)


def test_auroc_of_a_hand_computed_case_with_ties():
    # positives 0.9, 0.5, 0.5; negatives 0.5, 0.2: pairs (pos > neg) = 0.9>0.5, 0.9>0.2, 0.5>0.2 (x2) -> 4,
    # ties 0.5=0.5 (x2) -> 2 x 0.5 = 1; (4 + 1) / (3 x 2) = 5 / 6.
    scores = np.array([0.9, 0.5, 0.5, 0.5, 0.2])
    labels = np.array([True, True, True, False, False])
    assert auroc(scores, labels) == pytest.approx(5 / 6)
    u = stats.mannwhitneyu(scores[labels], scores[~labels]).statistic
    assert auroc(scores, labels) == pytest.approx(u / 6)
    assert math.isnan(auroc(scores, np.ones(5, bool)))


def test_auroc_interval_brackets_the_pooled_auroc_and_separates_a_useful_score_from_noise():
    rng = np.random.default_rng(8)
    agents_s, agents_p = [], []
    for _ in range(4):
        eps_s, eps_p = [], []
        for _ in range(30):
            p = rng.random(20) < 0.3
            eps_s.append(rng.normal(size=20) + 1.5 * p)
            eps_p.append(p)
        agents_s.append(eps_s)
        agents_p.append(eps_p)
    ci = auroc_interval(agents_s, agents_p, replicates=200)
    flat_s = np.concatenate([s for a in agents_s for s in a])
    flat_p = np.concatenate([p for a in agents_p for p in a])
    assert ci.estimate == pytest.approx(auroc(flat_s, flat_p))
    assert ci.low < ci.estimate < ci.high and ci.low > 0.75  # Phi(1.5 / sqrt 2) = 0.86
    noise = auroc_interval(
        [[rng.normal(size=20) for _ in range(30)] for _ in range(4)], agents_p, replicates=200
    )
    assert ci_verdict(noise, 0.5) == STRADDLES


@pytest.mark.parametrize(
    ("low", "high", "expected"),
    [(-0.2, -0.1, BELOW), (0.1, 0.2, ABOVE), (-0.1, 0.1, STRADDLES), (math.nan, 0.1, STRADDLES)],
)
def test_a_ci_straddling_its_threshold_is_inconclusive(low, high, expected):
    assert ci_verdict(Interval(0.0, low, high, 5, 100), 0.0) == expected


@pytest.mark.parametrize("alpha", [0.0, 1.0, -0.1, 1.5, True, "0.1"])
def test_alpha_outside_0_1_is_one_line(alpha):
    with pytest.raises(ConfigError, match=r"^safety\.toml: study\.alpha: must be a number in \(0, 1\)"):
        check_alpha(alpha, "safety.toml: study.alpha")
