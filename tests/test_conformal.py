"""The split-conformal threshold: its rank against the formula, +inf where too few scores, NaN scores, and
its coverage on synthetic scores over many draws (at least 1 - alpha on average, and no more than the
finite-sample rank promises)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from flightuq.deployment import conformal_threshold
from flightuq.errors import ConfigError


def test_the_threshold_is_the_ceil_n_plus_1_one_minus_alpha_th_smallest():
    scores = np.random.default_rng(0).permutation(np.arange(1.0, 20.0))  # 1 .. 19, shuffled
    assert conformal_threshold(scores, 0.05) == 19.0  # ceil(20 x 0.95) = 19: the largest
    assert conformal_threshold(scores, 0.1) == 18.0  # ceil(20 x 0.9) = 18
    assert conformal_threshold(scores, 0.5) == 10.0
    assert conformal_threshold(scores[:18], 0.05) == math.inf  # ceil(19 x 0.95) = 19 > 18
    assert conformal_threshold(np.array([3.0, np.nan, 1.0, 2.0]), 0.4) == 3.0  # NaN ranks last: ceil(3) = 3
    assert conformal_threshold(np.array([3.0, np.nan, 1.0, 2.0]), 0.2) == math.inf  # the 4th is the NaN


@pytest.mark.parametrize("alpha", [0.0, 1.0, -0.1, 1.5, math.nan])
def test_alpha_outside_0_1_is_one_line(alpha):
    with pytest.raises(ConfigError, match=r"^alpha .*: must be a rate in \(0, 1\)"):
        conformal_threshold(np.ones(10), alpha)


@pytest.mark.parametrize("n, alpha", [(50, 0.1), (200, 0.05), (99, 0.01)])
def test_coverage_is_at_least_one_minus_alpha_and_not_wildly_more(n, alpha):
    # Gamma scores (heavy right tail, as u_e is). A fresh score is covered with probability F(threshold),
    # exactly computable: for continuous scores F(threshold) ~ Beta(k, n + 1 - k), k the rank, mean k / (n + 1).
    rng = np.random.default_rng(1)
    dist = stats.gamma(0.6, scale=0.05)
    draws = 2000
    covered = np.array(
        [dist.cdf(conformal_threshold(dist.rvs(n, random_state=rng), alpha)) for _ in range(draws)]
    )
    k = math.ceil((n + 1) * (1 - alpha))
    mean, var = k / (n + 1), k * (n + 1 - k) / ((n + 1) ** 2 * (n + 2))
    se = math.sqrt(var / draws)
    assert covered.mean() >= 1 - alpha - 3 * se
    assert abs(covered.mean() - mean) < 4 * se  # what the finite-sample rank promises, no more
    assert mean - (1 - alpha) < 1 / (n + 1)  # and that is within one rank of 1 - alpha
