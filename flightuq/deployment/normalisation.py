"""Normalised uncertainty: each channel's raw u mapped to a score the monitor compares with its threshold.

Three scales, all monotone in u (so "higher score" always means "less confident"):
- `z`: (u - mean) / std over the replay buffer at (s, pi(s)) (the paper's default; threshold in standard
  deviations, e.g. 1);
- `gamma`: the CDF of a Gamma(k, theta) fitted to the same values by maximum likelihood with the location
  fixed at 0 (the paper's footnote: uncertainty is positive); a 0-1 scale, the fraction of training decisions
  that were more confident;
- `minmax`: (u - min) / (max - min) over a heading-averaged uncertainty field (the paper's Figure 2, where
  the threshold is 0.6); 0-1 on the field, beyond it outside the field's range;
- `robust-minmax`: the same over the field's 1st and 99th percentiles (`ROBUST_QUANTILES`) instead of its
  minimum and maximum, so that no small region sets the scale: on the paper's grid the detector's core (where
  p_d is 0.4-0.8 per decision) covers under 1 % of the cells, and with plain min-max it alone decides what 0.6
  means (u_a ~ 30, reached only within a few km of the detector). Scores fall below 0 and above 1 on the 1 %
  of the field at either end.

Pure numpy/scipy: the monitor and its tests need no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq.errors import ConfigError

METHODS = ("z", "gamma", "minmax", "robust-minmax")
ROBUST_QUANTILES = (0.01, 0.99)  # robust-minmax's "min" and "max": these quantiles of the field

# Smallest std / range used as a divisor: a constant channel scores 0 instead of dividing by zero.
_TINY = 1e-300


def buffer_stats(u: np.ndarray) -> dict[str, float]:
    """Mean, population std, count, min, max and the Gamma(k, theta) MLE (location 0) of one channel.

    Values are clipped at 1e-9 x their mean before the Gamma fit: the likelihood needs log u, and a variance
    that rounds to exactly 0 would otherwise send it to -inf."""
    u = np.asarray(u, dtype=np.float64).ravel()
    if u.size < 2 or not np.isfinite(u).all():
        raise ValueError(
            f"buffer_stats: need at least 2 finite values (got {u.size}, finite {np.isfinite(u).sum()})"
        )
    mean = float(u.mean())
    positive = np.maximum(u, max(mean, _TINY) * 1e-9)
    from scipy import stats  # scipy.stats takes ~0.4 s to import: only when a fit is made

    shape, _, scale = stats.gamma.fit(positive, floc=0.0)
    return {
        "count": int(u.size),
        "mean": mean,
        "std": float(u.std()),
        "min": float(u.min()),
        "max": float(u.max()),
        "gamma_shape": float(shape),
        "gamma_scale": float(scale),
    }


def field_range(values: np.ndarray) -> dict[str, float]:
    """min and max of a (heading-averaged) uncertainty field, NaNs ignored."""
    values = np.asarray(values, dtype=np.float64)
    return {"min": float(np.nanmin(values)), "max": float(np.nanmax(values))}


def robust_field_range(values: np.ndarray) -> dict[str, float]:
    """The `ROBUST_QUANTILES` of a (heading-averaged) uncertainty field as its "min" and "max", NaNs ignored
    (linear interpolation between cells, numpy's default)."""
    lo, hi = np.nanquantile(np.asarray(values, dtype=np.float64), ROBUST_QUANTILES)
    return {"min": float(lo), "max": float(hi)}


def robust_minmax(values: np.ndarray) -> np.ndarray:
    """(u - q01) / (q99 - q01) over the field itself (a constant field scores 0)."""
    values = np.asarray(values, dtype=np.float64)
    r = robust_field_range(values)
    return (values - r["min"]) / max(r["max"] - r["min"], _TINY)


@dataclass(frozen=True)
class ChannelScale:
    """score(u) for one channel under `method`, with that method's parameters."""

    method: str
    params: dict[str, float]

    def __call__(self, u: Any) -> Any:
        """Scores of u (a float or an array; same shape back)."""
        p = self.params
        if self.method == "z":
            return (u - p["mean"]) / max(p["std"], _TINY)
        if self.method == "gamma":
            from scipy import special  # ~0.2 s to import: only where a Gamma score is taken

            return special.gammainc(p["gamma_shape"], np.maximum(u, 0.0) / p["gamma_scale"])
        return (u - p["min"]) / max(p["max"] - p["min"], _TINY)

    def inverse(self, score: float) -> float:
        """The raw u that scores `score` (for showing a threshold in raw units)."""
        p = self.params
        if self.method == "z":
            return p["mean"] + score * p["std"]
        if self.method == "gamma":
            from scipy import special

            return float(special.gammaincinv(p["gamma_shape"], score) * p["gamma_scale"])
        return p["min"] + score * (p["max"] - p["min"])


@dataclass(frozen=True)
class Normaliser:
    """Both channels' scales under one method; `score(u_e, u_a) -> (s_e, s_a)`."""

    method: str
    epistemic: ChannelScale
    aleatoric: ChannelScale

    def score(self, u_e: Any, u_a: Any) -> tuple[Any, Any]:
        return self.epistemic(u_e), self.aleatoric(u_a)

    def describe(self) -> dict[str, Any]:
        return {"method": self.method, "epistemic": self.epistemic.params, "aleatoric": self.aleatoric.params}

    @classmethod
    def from_params(cls, method: str, epistemic: dict[str, float], aleatoric: dict[str, float]) -> Normaliser:
        """`epistemic`/`aleatoric`: `buffer_stats` output (z, gamma), `field_range` output (minmax) or
        `robust_field_range` output (robust-minmax)."""
        check_method(method)
        keys = {
            "z": ("mean", "std"),
            "gamma": ("gamma_shape", "gamma_scale"),
            "minmax": ("min", "max"),
            "robust-minmax": ("min", "max"),
        }[method]
        scales = []
        for params in (epistemic, aleatoric):
            chosen = {k: float(params[k]) for k in keys}
            if not all(math.isfinite(v) for v in chosen.values()):
                raise ValueError(f"Normaliser: non-finite {method} parameters {chosen}")
            scales.append(ChannelScale(method, chosen))
        return cls(method, *scales)


def check_method(method: str, option: str = "--normalise") -> str:
    if method not in METHODS:
        raise ConfigError(f"{option} {method}: must be one of {', '.join(METHODS)}")
    return method


def check_alpha(alpha: float, option: str = "--false-alarm-rate") -> float:
    if not (isinstance(alpha, int | float) and 0.0 < alpha < 1.0):
        raise ConfigError(f"{option} {alpha}: must be a rate in (0, 1), e.g. 0.05")
    return float(alpha)


def conformal_threshold(scores: np.ndarray, alpha: float) -> float:
    """The split-conformal threshold of held-out scores: the ceil((n + 1)(1 - alpha))-th smallest of the n
    scores, so a fresh score exchangeable with them exceeds it with probability <= alpha (and, without ties,
    > alpha - 1 / (n + 1)). +inf when that rank exceeds n: too few scores to promise alpha (n < 1/alpha - 1).
    NaN scores count as above every threshold (the monitor engages on them): they rank last."""
    check_alpha(alpha, "alpha")
    s = np.sort(np.where(np.isnan(scores), np.inf, np.asarray(scores, dtype=np.float64).ravel()))
    rank = math.ceil((len(s) + 1) * (1.0 - alpha) - 1e-9)  # 1e-9: (n + 1)(1 - alpha) integral up to rounding
    return float(s[rank - 1]) if 1 <= rank <= len(s) else math.inf
