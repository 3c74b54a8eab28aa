"""Verdicts by confidence interval: the per-seed bootstrap's CI against a closed form, a CI straddling its
threshold is inconclusive (never held), fewer than three seeds are inconclusive, and a finding's rule on
per-seed values says held / did not hold / inconclusive by its CI."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom

from flightuq.study.statistics import seed_interval
from flightuq.study.verdicts import HELD, INCONCLUSIVE, NOT_HELD, all_of, evidence, noise_floor


@pytest.mark.parametrize(("seeds", "ones"), [(40, 10), (25, 20)])
def test_the_seed_bootstrap_of_a_share_matches_the_binomial_closed_form(seeds, ones):
    # Resampling n seeds of which k succeeded gives Binomial(n, k/n) / n: the percentile CI's ends are its
    # quantiles (to the replicates' resolution: one step of 1/n).
    found = seed_interval([1.0] * ones + [0.0] * (seeds - ones), episodes=20)
    p = ones / seeds
    low, high = binom.ppf([0.025, 0.975], seeds, p) / seeds
    assert found.estimate == pytest.approx(p)
    assert abs(found.low - low) <= 1 / seeds + 1e-12 and abs(found.high - high) <= 1 / seeds + 1e-12
    assert found.agents == seeds and found.n == seeds * 20


def test_the_seed_bootstrap_of_normal_values_has_the_normal_width():
    values = np.random.default_rng(3).normal(2.0, 1.0, size=400)
    found = seed_interval(values)
    half = 1.96 * values.std() / np.sqrt(len(values))  # the bootstrap's variance is the population's / n
    assert (found.high - found.low) / 2 == pytest.approx(half, rel=0.1)
    assert found.low < values.mean() < found.high


def test_a_ci_straddling_its_threshold_is_inconclusive_never_held():
    straddles = evidence("x", {0: 0.5, 1: 0.9, 2: 1.3, 3: 0.7}, 0.8, supports_above=True)
    assert straddles.interval.low < 0.8 < straddles.interval.high and straddles.says == INCONCLUSIVE
    above = evidence("x", {0: 1.0, 1: 1.1, 2: 1.2}, 0.8, supports_above=True)
    assert above.says == HELD
    assert evidence("x", {0: 1.0, 1: 1.1, 2: 1.2}, 0.8, supports_above=False).says == NOT_HELD
    # Two seeds: their CI is their two values, however far from the threshold.
    two = evidence("x", {0: 5.0, 1: 6.0}, 0.8, supports_above=True)
    assert two.says == INCONCLUSIVE
    assert two.text() == "x: 5.5 (n = 2 seeds: no CI under 3 seeds); claim > 0.8: inconclusive"
    assert evidence("x", {0: float("nan")}, 0.8, supports_above=True) is None
    assert all_of([above, straddles]) == INCONCLUSIVE and all_of([above, above]) == HELD
    assert all_of([above, evidence("x", {0: 0.1, 1: 0.2, 2: 0.3}, 0.8, True)]) == NOT_HELD


def test_the_noise_floor_is_the_largest_difference_between_two_seeds_of_the_control():
    assert noise_floor({0: 0.3, 1: 0.5, 2: 0.45, 5: 0.2}) == pytest.approx(0.3)
    assert noise_floor({0: 0.3}) is None and noise_floor({}) is None
    shown = evidence("x", {0: 1.0, 1: 1.1, 2: 1.2}, 0.8, True, control={0: 0.3, 1: 0.5})
    assert "two identical configurations differ by up to 0.2" in shown.text()
    assert "(95% CI, n = 3 seeds)" in shown.text()
