"""The uncertainty channels: their names, their raw quantities, and what watching "both" means.

u_e (epistemic) and u_a (aleatoric) are scored separately; "both" watches the larger of the two scores
(normalised scores share a scale, raw values do not). The monitor, the contingencies, the fields and the
reports all take these names and this rule from here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

CHANNELS = ("epistemic", "aleatoric")
BOTH = "both"
WATCHED = (*CHANNELS, BOTH)  # what a monitor or a field may watch
RAW_NAME = {"epistemic": "u_e", "aleatoric": "u_a"}
POLICY = "policy"  # the controller name of the policy itself, beside the contingencies' names


def scores(channel: str, s_e: Any, s_a: Any) -> Any:
    """The watched channel's scores, elementwise (for "both" the larger of the two; NaN stays NaN)."""
    if channel == BOTH:
        return np.maximum(s_e, s_a)
    return s_e if channel == "epistemic" else s_a


def deciding(channel: str, s_e: float, s_a: float) -> tuple[str, float]:
    """The channel that decides one decision and its score: for "both" the larger, the epistemic on a tie
    or where it is NaN (NaN counts as above any threshold)."""
    if channel != BOTH:
        return channel, float(s_e if channel == "epistemic" else s_a)
    if math.isnan(s_e) or (not math.isnan(s_a) and s_e >= s_a):
        return "epistemic", float(s_e)
    return "aleatoric", float(s_a)
