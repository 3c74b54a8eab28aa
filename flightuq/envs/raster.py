"""Drawing on an (H, W, 3) uint8 image with numpy alone: points, polylines, discs and triangles.

Positions are (column, row) floats in pixels; pixel (c, r) covers [c, c + 1) x [r, r + 1), so a point lands in
the pixel `floor` gives. Whatever falls outside the image, and any non-finite position, is left out (clipped).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

RGB = tuple[int, int, int]


def points(image: np.ndarray, cols: np.ndarray, rows: np.ndarray, color: RGB, width: int = 1) -> None:
    """The pixels under the points, each grown to a `width` x `width` square around it."""
    c, r = np.floor(cols), np.floor(rows)
    if width > 1:
        offsets = np.arange(width) - (width - 1) // 2
        dc, dr = (a.ravel() for a in np.meshgrid(offsets, offsets))  # every pixel of the square
        c, r = (np.ravel(c)[:, None] + dc).ravel(), (np.ravel(r)[:, None] + dr).ravel()
    height, width_px = image.shape[:2]
    # NaN fails every comparison, so non-finite points are left out with those outside.
    inside = (c >= 0) & (c < width_px) & (r >= 0) & (r < height)
    image[r[inside].astype(np.intp), c[inside].astype(np.intp)] = color


def polyline(image: np.ndarray, cols: np.ndarray, rows: np.ndarray, color: RGB, width: int = 1) -> None:
    """The segments joining consecutive vertices, each sampled at the same n points, n set by the longest
    segment for half-pixel spacing (so no pixel is skipped).

    Sampling is capped at twice the image's perimeter per segment: a longer segment can show gaps (nothing
    the env draws comes near: a decision moves the aircraft a pixel or so)."""
    c, r = np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64)
    dc, dr = c[1:] - c[:-1], r[1:] - r[:-1]
    # fmax passes over NaN: a segment to a non-finite vertex (left out anyway) sets no sampling.
    longest = max(np.fmax.reduce(np.abs(dc), initial=0.0), np.fmax.reduce(np.abs(dr), initial=0.0))
    n = int(min(2.0 * longest, 4.0 * sum(image.shape[:2]))) + 2
    t = np.linspace(0.0, 1.0, n)
    points(image, c[:-1, None] + dc[:, None] * t, r[:-1, None] + dr[:, None] * t, color, width)
    if len(c) == 1:
        points(image, c, r, color, width)


def disc(image: np.ndarray, col: float, row: float, radius: float, color: RGB) -> None:
    """The pixels whose centres lie within `radius` of (col, row)."""
    _fill(
        image,
        col - radius,
        col + radius,
        row - radius,
        row + radius,
        color,
        lambda x, y: (x - col) ** 2 + (y - row) ** 2 <= radius * radius,
    )


def triangle(image: np.ndarray, vertices: np.ndarray, color: RGB) -> None:
    """The pixels whose centres lie inside the triangle of three (col, row) vertices (either winding)."""
    (x0, y0), (x1, y1), (x2, y2) = np.asarray(vertices, dtype=np.float64).tolist()

    def inside(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # Inside: on the same side of all three edges (their cross products share a sign).
        e0 = (x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)
        e1 = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        e2 = (x0 - x2) * (y - y2) - (y0 - y2) * (x - x2)
        return (np.minimum(np.minimum(e0, e1), e2) >= 0) | (np.maximum(np.maximum(e0, e1), e2) <= 0)

    _fill(image, min(x0, x1, x2), max(x0, x1, x2), min(y0, y1, y2), max(y0, y1, y2), color, inside)


def _fill(
    image: np.ndarray,
    c0: float,
    c1: float,
    r0: float,
    r1: float,
    color: RGB,
    inside: Callable[[np.ndarray, np.ndarray], np.ndarray],
) -> None:
    """Set the pixels of the box [c0, c1] x [r0, r1] (clipped to the image) whose centres are `inside`."""
    if not all(math.isfinite(v) for v in (c0, c1, r0, r1)):
        return
    height, width = image.shape[:2]
    ca, cb = max(math.floor(c0), 0), min(math.floor(c1) + 1, width)
    ra, rb = max(math.floor(r0), 0), min(math.floor(r1) + 1, height)
    if ca >= cb or ra >= rb:
        return
    x = np.arange(ca, cb)[None, :] + 0.5
    y = np.arange(ra, rb)[:, None] + 0.5
    image[ra:rb, ca:cb][inside(x, y)] = color
