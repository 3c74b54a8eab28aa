"""Colours shared by every recording: controllers, backends, scene elements and the field colour map."""

from __future__ import annotations

import zlib

import numpy as np

RGBA = tuple[int, int, int, int]

# Controller that made a decision; the track and the state timeline use the same colours. The policy is
# green, the baseline blue, and every other controller (a contingency) a purple picked by its name.
POLICY_COLOR: RGBA = (40, 180, 70, 255)
BASELINE_COLOR: RGBA = (30, 110, 220, 255)
CONTINGENCY_COLORS: tuple[RGBA, ...] = (
    (150, 70, 200, 255),
    (110, 40, 160, 255),
    (190, 120, 230, 255),
    (130, 50, 120, 255),
    (170, 90, 180, 255),
    (90, 60, 190, 255),
)
CONTROLLER_COLORS: dict[str, RGBA] = {
    "policy": POLICY_COLOR,
    "baseline": BASELINE_COLOR,
    "heuristic": CONTINGENCY_COLORS[0],
}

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
    "nearest_detector_m": (220, 40, 40, 255),
    "reward": (40, 160, 70, 255),
    "heading_deg": (150, 70, 200, 255),
    "bank_deg": (150, 70, 200, 255),
    "action": (30, 120, 230, 255),
    "altitude_m": (90, 90, 90, 255),
    "airspeed_mps": (0, 150, 160, 255),
    "drift_deg": (0, 150, 160, 255),
    "turbulence_level": (230, 120, 0, 255),
    "divergence_m": (200, 40, 60, 255),
}

# Reward terms share one view: the usual ones have their own colour, others one picked by name.
REWARD_TERM_COLORS: dict[str, RGBA] = {
    "heading": (30, 120, 230, 255),
    "success_bonus": (40, 160, 70, 255),
    "detection_penalty": (220, 40, 40, 255),
}
OTHER_TERM_COLORS: tuple[RGBA, ...] = (
    (240, 130, 20, 255),
    (0, 150, 160, 255),
    (150, 70, 200, 255),
    (90, 90, 90, 255),
)

DETECTOR_COLOR: RGBA = (220, 40, 40, 255)
RANGE_RING_COLORS: tuple[RGBA, ...] = ((220, 40, 40, 255), (240, 150, 150, 255))
GOAL_COLOR: RGBA = (240, 200, 0, 255)
START_COLOR: RGBA = (20, 20, 20, 255)
WIND_COLOR: RGBA = (0, 130, 200, 255)
# Turbulence zones by MIL-F-8785C level (1-7): yellow (light, 3) through orange (moderate, 4) to dark red
# (severe, 6; 7); the disc is drawn translucent over the map, its ring opaque.
TURBULENCE_COLORS: tuple[RGBA, ...] = (
    (250, 240, 150, 255),
    (250, 225, 90, 255),
    (245, 200, 30, 255),
    (240, 140, 20, 255),
    (225, 90, 20, 255),
    (200, 30, 30, 255),
    (130, 0, 40, 255),
)
ZONE_FILL_ALPHA = 60


def turbulence_color(level: int, alpha: int = 255) -> RGBA:
    r, g, b, _ = TURBULENCE_COLORS[min(max(int(level), 1), len(TURBULENCE_COLORS)) - 1]
    return r, g, b, alpha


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


def _by_name(name: str, palette: tuple[RGBA, ...]) -> RGBA:
    """The same colour for a name in every process and run (crc32, unlike hash(), is not salted)."""
    return palette[zlib.crc32(name.encode()) % len(palette)]


def controller_color(name: str) -> RGBA:
    return CONTROLLER_COLORS.get(name) or _by_name(name, CONTINGENCY_COLORS)


def controller_colors(names: np.ndarray) -> np.ndarray:
    """(n, 4) uint8 colours for an array of controller names."""
    unique, which = np.unique(names, return_inverse=True)
    table = np.array([controller_color(str(name)) for name in unique], dtype=np.uint8).reshape(-1, 4)
    return table[which]


def reward_term_color(term: str) -> RGBA:
    return REWARD_TERM_COLORS.get(term) or _by_name(term, OTHER_TERM_COLORS)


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
