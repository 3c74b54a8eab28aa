"""The function types that policies and uncertainty estimates are passed around as (one definition each)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Policy = Callable[[np.ndarray], np.ndarray]
"""A batch of observations (B, obs) -> a batch of env actions (B, act)."""

Uncertainty = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""(observations (B, obs), agent actions (B, act)) -> (u_e (B,), u_a (B,)) at those actions."""

PolicyUncertainty = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Observations (B, obs) -> (u_e (B,), u_a (B,)) at the policy's own action pi(s): what fields map and the
deployment monitor watches."""
