"""Study statistics: a paired hierarchical bootstrap over agents x episodes, AUROC with its CI, and the
verdict a confidence interval supports against a threshold.

The hierarchical bootstrap resamples agents (training seeds) with replacement, then episodes within each
drawn agent with replacement: the CI then covers both the spread between agents and between starts, where
pooling every episode as one sample would credit five agents' worth of evidence to one. The estimate is the
mean over agents of each agent's mean, so every agent weighs the same whatever its episode count.
Percentile intervals; every draw from a seeded `np.random.Generator`, so the same data and seed give the
same interval.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightuq.errors import ConfigError

BOOTSTRAP_REPLICATES = 2000
AUROC_REPLICATES = 400  # each replicate re-ranks every decision: fewer, the CI's ends move by < 0.005
CONFIDENCE = 0.95
STATISTICS_SEED = 0
# A CI from fewer seeds is no CI: two seeds' bootstrap is their two values, one seed's a point.
MIN_SEEDS = 3

# Verdict words of `ci_verdict`.
BELOW = "below"
ABOVE = "above"
STRADDLES = "straddles"


@dataclass(frozen=True)
class Interval:
    """A point estimate with its percentile CI (`level`), from `replicates` bootstrap replicates over
    `agents` agents and `n` observations in all."""

    estimate: float
    low: float
    high: float
    agents: int
    n: int
    level: float = CONFIDENCE
    replicates: int = 0

    @property
    def from_enough_seeds(self) -> bool:
        """Whether it is a CI at all: a bootstrap over fewer than MIN_SEEDS agents is not (one resamples to
        itself). A verdict on it is inconclusive, and its text gives the estimate without brackets."""
        return self.agents >= MIN_SEEDS

    def to_dict(self) -> dict[str, float | int]:
        return {
            "estimate": self.estimate,
            "low": self.low,
            "high": self.high,
            "agents": self.agents,
            "n": self.n,
            "level": self.level,
            "replicates": self.replicates,
        }

    def text(self, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
        """ "+2.5 [+0.5, +4.0]" (values x scale)."""
        f = f"{{:+.{digits}f}}"
        return (
            f"{f.format(self.estimate * scale)}{unit} "
            f"[{f.format(self.low * scale)}, {f.format(self.high * scale)}]"
        )


def _padded(groups: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(A, E_max) values padded with NaN, and each group's size (A,)."""
    sizes = np.array([len(g) for g in groups], dtype=np.int64)
    out = np.full((len(groups), int(sizes.max())), np.nan)
    for i, g in enumerate(groups):
        out[i, : len(g)] = g
    return out, sizes


def _check_groups(groups: Sequence[np.ndarray], what: str) -> list[np.ndarray]:
    arrays = [np.asarray(g, dtype=np.float64).ravel() for g in groups]
    arrays = [a for a in arrays if a.size]
    if not arrays:
        raise ValueError(f"{what}: no observations")
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{what}: non-finite values")
    return arrays


def hierarchical_bootstrap(
    groups: Sequence[np.ndarray],
    *,
    replicates: int = BOOTSTRAP_REPLICATES,
    level: float = CONFIDENCE,
    seed: int = STATISTICS_SEED,
) -> Interval:
    """CI of the mean over agents of each agent's mean; `groups[a]` holds agent a's per-episode values (for a
    paired comparison, each episode's difference between the arms on the same start)."""
    arrays = _check_groups(groups, "hierarchical_bootstrap")
    values, sizes = _padded(arrays)
    n_agents, width = values.shape
    rng = np.random.default_rng(seed)
    picked = rng.integers(0, n_agents, size=(replicates, n_agents))  # agents, with replacement
    # Episodes within each drawn agent: uniform indices below that agent's size, the padding never drawn.
    u = rng.random((replicates, n_agents, width))
    idx = np.minimum((u * sizes[picked][..., None]).astype(np.int64), sizes[picked][..., None] - 1)
    drawn = values[picked[..., None], idx]
    mask = np.arange(width)[None, None, :] < sizes[picked][..., None]
    agent_means = np.where(mask, drawn, 0.0).sum(axis=2) / sizes[picked]
    stats = agent_means.mean(axis=1)
    estimate = float(np.mean([a.mean() for a in arrays]))
    low, high = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return Interval(estimate, float(low), float(high), n_agents, int(sizes.sum()), level, replicates)


def seed_interval(
    values: Sequence[float],
    *,
    episodes: int = 1,
    replicates: int = BOOTSTRAP_REPLICATES,
    level: float = CONFIDENCE,
    seed: int = STATISTICS_SEED,
) -> Interval:
    """CI of the mean over seeds of one value per seed (a measure read from each seed's run, e.g. a ratio of
    its field means or its steps to a target): `hierarchical_bootstrap` with one observation per agent, i.e.
    seeds drawn with replacement. `episodes`: the episodes behind each seed's value (n = seeds x episodes
    in the interval; 1 where the value is not an episode average)."""
    found = hierarchical_bootstrap([[v] for v in values], replicates=replicates, level=level, seed=seed)
    return dataclasses.replace(found, n=found.agents * max(1, int(episodes)))


def paired_difference(
    treated: Sequence[np.ndarray],
    control: Sequence[np.ndarray],
    **kwargs: float | int,
) -> Interval:
    """`hierarchical_bootstrap` of treated - control, episode by episode on the same starts: each agent's
    arrays must be the same length (episode i of both arms flew the same start)."""
    if len(treated) != len(control):
        raise ValueError(f"paired_difference: {len(treated)} agents treated, {len(control)} control")
    diffs = []
    for t, c in zip(treated, control, strict=True):
        t, c = np.asarray(t, dtype=np.float64), np.asarray(c, dtype=np.float64)
        if t.shape != c.shape:
            raise ValueError(f"paired_difference: unpaired episodes ({t.shape} treated, {c.shape} control)")
        diffs.append(t - c)
    return hierarchical_bootstrap(diffs, **kwargs)  # type: ignore[arg-type]


# ---- AUROC


def _weighted_auroc(codes: np.ndarray, positive: np.ndarray, weights: np.ndarray, n_codes: int) -> float:
    """AUROC of scores given as their rank codes (ties share a code), each observation counted `weights`
    times: P(score_pos > score_neg) + 0.5 P(equal)."""
    pos = np.bincount(codes, weights=weights * positive, minlength=n_codes)
    neg = np.bincount(codes, weights=weights * ~positive, minlength=n_codes)
    total_pos, total_neg = pos.sum(), neg.sum()
    if total_pos == 0 or total_neg == 0:
        return math.nan
    neg_below = np.cumsum(neg) - neg
    return float((pos * (neg_below + 0.5 * neg)).sum() / (total_pos * total_neg))


def auroc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of `scores` for the labels `positive` (ties count one half): the
    Mann-Whitney U of the positives over the negatives / (n_pos n_neg). NaN without both classes."""
    scores = np.asarray(scores, dtype=np.float64).ravel()
    positive = np.asarray(positive, dtype=bool).ravel()
    if scores.shape != positive.shape:
        raise ValueError(f"auroc: {scores.shape} scores, {positive.shape} labels")
    _, codes = np.unique(scores, return_inverse=True)
    return _weighted_auroc(codes, positive, np.ones(len(scores)), int(codes.max()) + 1 if len(codes) else 0)


def auroc_interval(
    scores: Sequence[Sequence[np.ndarray]],
    positive: Sequence[Sequence[np.ndarray]],
    *,
    replicates: int = AUROC_REPLICATES,
    level: float = CONFIDENCE,
    seed: int = STATISTICS_SEED,
) -> Interval:
    """AUROC over every decision, with the hierarchical bootstrap's CI: `scores[a][e]` are agent a's
    episode e's per-decision scores, `positive[a][e]` their labels. A replicate draws agents, then episodes
    within them, and counts each drawn episode's decisions as often as it was drawn."""
    flat_s, flat_p, episode_of, agent_of_episode, n_episodes = [], [], [], [], []
    k = 0
    for a, (agent_s, agent_p) in enumerate(zip(scores, positive, strict=True)):
        n_episodes.append(len(agent_s))
        for s, p in zip(agent_s, agent_p, strict=True):
            s, p = np.asarray(s, dtype=np.float64).ravel(), np.asarray(p, dtype=bool).ravel()
            if s.shape != p.shape:
                raise ValueError(f"auroc_interval: agent {a}: {s.shape} scores, {p.shape} labels")
            flat_s.append(s)
            flat_p.append(p)
            episode_of.append(np.full(len(s), k))
            agent_of_episode.append(a)
            k += 1
    if not flat_s or not sum(len(s) for s in flat_s):
        raise ValueError("auroc_interval: no decisions")
    s_all, p_all, e_all = np.concatenate(flat_s), np.concatenate(flat_p), np.concatenate(episode_of)
    if not np.isfinite(s_all).all():
        raise ValueError("auroc_interval: non-finite scores")
    _, codes = np.unique(s_all, return_inverse=True)
    n_codes = int(codes.max()) + 1
    estimate = _weighted_auroc(codes, p_all, np.ones(len(s_all)), n_codes)
    starts = np.cumsum([0, *n_episodes])
    rng = np.random.default_rng(seed)
    n_agents = len(n_episodes)
    stats = np.empty(replicates)
    for b in range(replicates):
        counts = np.zeros(k)
        for a in rng.integers(0, n_agents, size=n_agents):
            if n_episodes[a]:
                np.add.at(counts, starts[a] + rng.integers(0, n_episodes[a], size=n_episodes[a]), 1.0)
        stats[b] = _weighted_auroc(codes, p_all, counts[e_all], n_codes)
    finite = stats[np.isfinite(stats)]
    low, high = np.quantile(finite, [(1 - level) / 2, (1 + level) / 2]) if finite.size else (math.nan,) * 2
    return Interval(estimate, float(low), float(high), n_agents, len(s_all), level, replicates)


# ---- verdicts


def ci_verdict(interval: Interval, threshold: float = 0.0) -> str:
    """Where the CI lies against `threshold`: BELOW (its upper end under it), ABOVE (its lower end over it),
    or STRADDLES (it contains the threshold: the data cannot tell, "inconclusive" / "no detectable effect")."""
    if not (math.isfinite(interval.low) and math.isfinite(interval.high)):
        return STRADDLES
    if interval.high < threshold:
        return BELOW
    if interval.low > threshold:
        return ABOVE
    return STRADDLES


def check_alpha(alpha: float, where: str) -> float:
    """A miscoverage level: a number in (0, 1)."""
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0.0 < alpha < 1.0:
        raise ConfigError(f"{where}: must be a number in (0, 1) (got {alpha!r})")
    return float(alpha)
