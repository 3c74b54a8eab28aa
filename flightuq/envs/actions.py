"""The action check every env of the heading task makes before it steps.

An action is one heading command in [-1, 1] per aircraft (values outside are clipped, as the task has always
done); what cannot be a heading command is a `ValueError` naming what was given and what is allowed, as
Gymnasium's own envs reject a wrong action: another number of values (a second element used to be ignored)
or a value that is NaN or infinite (NaN used to fail deep inside with "cannot convert float NaN to integer").
"""

from __future__ import annotations

from typing import Any

import numpy as np

_ALLOWED = "one finite heading command in [-1, 1] (outside it is clipped)"


def single_action(action: Any) -> float:
    """The heading command of a single env's `step(action)`: a number or an array of one value."""
    values = np.asarray(action, dtype=np.float64)
    if values.size != 1 or values.ndim > 1:
        raise ValueError(f"action {_shown(action)}: shape {values.shape}; allowed: shape (1,), {_ALLOWED}")
    value = float(values.flat[0])
    if not np.isfinite(value):
        raise ValueError(f"action {_shown(action)}: not finite; allowed: {_ALLOWED}")
    return value


def batch_actions(actions: Any, num_envs: int) -> np.ndarray:
    """The (num_envs,) heading commands of a vector env's `step(actions)`: shape (num_envs, 1) as its
    `action_space` says, or (num_envs,)."""
    values = np.asarray(actions, dtype=np.float64)
    if values.shape not in ((num_envs, 1), (num_envs,)):
        raise ValueError(
            f"actions: shape {values.shape}; allowed: ({num_envs}, 1) or ({num_envs},), {_ALLOWED} per aircraft"
        )
    values = values.reshape(num_envs)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ValueError(
            f"actions: not finite for aircraft {', '.join(map(str, bad[:5]))} "
            f"({', '.join(map(str, values[bad[:5]]))}); allowed: {_ALLOWED} per aircraft"
        )
    return values


def _shown(action: Any) -> str:
    text = np.array2string(np.asarray(action), threshold=6) if not np.isscalar(action) else repr(action)
    return text.replace("\n", " ")
