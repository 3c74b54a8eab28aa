"""Colours shared by every recording: controllers, backends, scene elements and the field colour map."""

from __future__ import annotations

import numpy as np

RGBA = tuple[int, int, int, int]

# Controller that made a decision; the track and the state timeline use the same colours.
CONTROLLER_COLORS: dict[str, RGBA] = {
    "policy": (40, 180, 70, 255),  # green
    "heuristic": (150, 70, 200, 255),  # purple
}
UNKNOWN_CONTROLLER_COLOR: RGBA = (150, 150, 150, 255)

# Compare runs colour the track by backend instead (two flights of the same controller).
BACKEND_COLORS: tuple[RGBA, ...] = ((30, 120, 230, 255), (240, 130, 20, 255), (200, 40, 60, 255))

# Time series, one colour per quantity (every episode of a run draws that quantity in the same colour).
SERIES_COLORS: dict[str, RGBA] = {
    "u_e": (30, 120, 230, 255),
    "u_a": (240, 130, 20, 255),
    "threshold": (220, 40, 40, 255),
    "u_e_norm": (30, 120, 230, 255),
    "u_a_norm": (240, 130, 20, 255),
    "p_d": (220, 40, 40, 255),
    "reward": (40, 160, 70, 255),
    "heading_deg": (150, 70, 200, 255),
    "altitude_m": (90, 90, 90, 255),
    "airspeed_mps": (0, 150, 160, 255),
    "divergence_m": (200, 40, 60, 255),
}

DETECTOR_COLOR: RGBA = (220, 40, 40, 255)
RANGE_RING_COLORS: tuple[RGBA, ...] = ((220, 40, 40, 255), (240, 150, 150, 255))
GOAL_COLOR: RGBA = (240, 200, 0, 255)
START_COLOR: RGBA = (20, 20, 20, 255)

# Rerun's colour-map name for field images, and a matching table for points we colour ourselves.
FIELD_COLORMAP = "viridis"
_VIRIDIS_ANCHORS = np.array(
    [
        (68, 1, 84),
        (72, 40, 120),
        (62, 73, 137),
        (49, 104, 142),
        (38, 130, 142),
        (31, 158, 137),
        (53, 183, 121),
        (110, 206, 88),
        (253, 231, 37),
    ],
    dtype=np.float64,
)


def controller_color(mode: str) -> RGBA:
    return CONTROLLER_COLORS.get(mode, UNKNOWN_CONTROLLER_COLOR)


def controller_colors(modes: np.ndarray) -> np.ndarray:
    """(n, 4) uint8 colours for an array of controller names."""
    out = np.empty((len(modes), 4), dtype=np.uint8)
    out[:] = UNKNOWN_CONTROLLER_COLOR
    for mode, color in CONTROLLER_COLORS.items():
        out[modes == mode] = color
    return out


def colormap(values: np.ndarray, value_range: tuple[float, float]) -> np.ndarray:
    """Viridis colours (..., 4) uint8 for `values` scaled linearly over `value_range`; NaN is transparent."""
    lo, hi = value_range
    scaled = (np.asarray(values, dtype=np.float64) - lo) / (hi - lo if hi > lo else 1.0)
    scaled = np.clip(np.nan_to_num(scaled, nan=0.0), 0.0, 1.0) * (len(_VIRIDIS_ANCHORS) - 1)
    below = np.minimum(np.floor(scaled).astype(int), len(_VIRIDIS_ANCHORS) - 2)
    frac = (scaled - below)[..., None]
    rgb = _VIRIDIS_ANCHORS[below] * (1.0 - frac) + _VIRIDIS_ANCHORS[below + 1] * frac
    alpha = np.where(np.isnan(np.asarray(values, dtype=np.float64)), 0, 255)[..., None]
    return np.concatenate([np.rint(rgb), alpha], axis=-1).astype(np.uint8)
