"""`render_mode="rgb_array"`: a top-down frame of the scenario and the flight, drawn with numpy alone.

The frame shows, north up: the detectors (dark red dots) with range rings at 1x range (p_d = 37 %, red) and
2x range (1.8 %, pink), the goal line (gold), the start (green; its box outlined where it has extent), the
track flown this episode (blue) and the aircraft (black triangle, nose along its heading, with a heading line).

Projection: equirectangular with square pixels at the view's middle latitude (a degree of longitude is
cos(lat_mid) of a degree of latitude across), so distances read true near the scenario, where a few
degrees of latitude change the scale by well under 1 %. The view is fixed per scenario and frame size
(`scene_bounds`): the start box, every detector's 2x ring and the goal line, with a 10 % margin, widened
to the frame's aspect. A flight that leaves it is clipped; the aircraft is then drawn on the frame's edge,
where it left, so it stays in sight. The view does not wrap around the antimeridian.

Cost: the scene is drawn once (a few ms); each frame adds the track flown since the last frame to a kept
canvas and returns a copy of it with the aircraft on top: ~0.15 ms a frame at 400 x 400, ~0.45 ms at
1024 x 1024 (CPU time on a shared 2-core machine), so a video can take every decision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightuq import geodesy
from flightuq.envs import raster
from flightuq.scenario import Scenario

COLORS: dict[str, raster.RGB] = {
    "background": (246, 246, 240),
    "goal": (230, 180, 0),
    "ring_1x": (220, 40, 40),
    "ring_2x": (240, 160, 160),
    "detector": (130, 0, 0),
    "start": (40, 160, 70),
    "track": (30, 120, 230),
    "aircraft": (20, 20, 20),
}
MARGIN = 0.10  # of the scene's larger extent, on every side
RING_POINTS = 181


@dataclass(frozen=True)
class Bounds:
    """The frame's edges in degrees: column 0 starts at `west_deg`, row 0 at `north_deg`."""

    west_deg: float
    east_deg: float
    south_deg: float
    north_deg: float
    width: int
    height: int

    def to_pixels(self, lat_deg: Any, lon_deg: Any) -> tuple[Any, Any]:
        """(column, row) in pixels, floats: pixel (c, r) covers [c, c + 1) x [r, r + 1)."""
        col = (np.asarray(lon_deg) - self.west_deg) * (self.width / (self.east_deg - self.west_deg))
        row = (self.north_deg - np.asarray(lat_deg)) * (self.height / (self.north_deg - self.south_deg))
        return col, row


def ring(lat_deg: float, lon_deg: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of a closed geodesic circle around a point."""
    n = RING_POINTS
    lat, lon, _ = geodesy.forward(
        np.full(n, lat_deg), np.full(n, lon_deg), np.linspace(0.0, 360.0, n), np.full(n, radius_m)
    )
    return lat, lon


def scene_bounds(scenario: Scenario, width: int, height: int) -> Bounds:
    """The view of a scenario for a frame of `width` x `height` pixels (see the module docstring)."""
    lats = [*scenario.start.lat_deg]
    lons = [*scenario.start.lon_deg]
    for d in scenario.detectors:
        lat, lon = ring(d.lat_deg, d.lon_deg, 2.0 * d.range_m)
        lats += [float(lat.min()), float(lat.max())]
        lons += [float(lon.min()), float(lon.max())]
    (lons if scenario.goal.line == "meridian" else lats).append(scenario.goal.at_deg)
    south, north, west, east = min(lats), max(lats), min(lons), max(lons)
    mid_lat = 0.5 * (south + north)
    squash = math.cos(math.radians(mid_lat))  # degrees of latitude per degree of longitude, across
    tall, wide = north - south, (east - west) * squash
    pad = MARGIN * max(tall, wide, 1e-3)
    tall, wide = tall + 2 * pad, wide + 2 * pad
    tall, wide = max(tall, wide * height / width), max(wide, tall * width / height)  # the frame's aspect
    mid_lon = 0.5 * (west + east)
    return Bounds(
        mid_lon - 0.5 * wide / squash,
        mid_lon + 0.5 * wide / squash,
        mid_lat - 0.5 * tall,
        mid_lat + 0.5 * tall,
        width,
        height,
    )


class TopDownView:
    """Frames of one env's flight: `reset(info)` at each reset, `step(info, reward)` after each decision,
    `render()` for the frame (H, W, 3) uint8."""

    def __init__(self, scenario: Scenario, width: int, height: int) -> None:
        self.bounds = scene_bounds(scenario, width, height)
        self.marker_px = max(7.0, min(width, height) / 32.0)  # the aircraft's length
        self._background = self._draw_scene(scenario)
        self._canvas = self._background.copy()
        self._pending: list[tuple[float, float]] = []  # positions flown but not drawn yet
        self._last: tuple[float, float] | None = None  # the last position drawn on the canvas
        self._aircraft = (math.nan, math.nan, 0.0)  # lat, lon, heading

    def _draw_scene(self, scenario: Scenario) -> np.ndarray:
        b = self.bounds
        image = np.empty((b.height, b.width, 3), dtype=np.uint8)
        image[:] = COLORS["background"]
        for d in scenario.detectors:
            for k, name in ((2.0, "ring_2x"), (1.0, "ring_1x")):
                raster.polyline(image, *b.to_pixels(*ring(d.lat_deg, d.lon_deg, k * d.range_m)), COLORS[name])
        goal = scenario.goal.at_deg
        if scenario.goal.line == "meridian":
            line = b.to_pixels([b.south_deg, b.north_deg], [goal, goal])
        else:
            line = b.to_pixels([goal, goal], [b.west_deg, b.east_deg])
        raster.polyline(image, *line, COLORS["goal"], width=2)
        (lat0, lat1), (lon0, lon1) = scenario.start.lat_deg, scenario.start.lon_deg
        if (lat0, lon0) != (lat1, lon1):
            raster.polyline(
                image,
                *b.to_pixels([lat0, lat0, lat1, lat1, lat0], [lon0, lon1, lon1, lon0, lon0]),
                COLORS["start"],
            )
        col, row = b.to_pixels(0.5 * (lat0 + lat1), 0.5 * (lon0 + lon1))
        raster.points(image, [col], [row], COLORS["start"], width=5)
        for d in scenario.detectors:
            raster.disc(image, *b.to_pixels(d.lat_deg, d.lon_deg), 3.0, COLORS["detector"])
        return image

    def reset(self, info: dict[str, Any]) -> None:
        self._canvas[:] = self._background
        self._last = None
        self._pending = []
        self.step(info, 0.0)

    def step(self, info: dict[str, Any], reward: float) -> None:
        self._aircraft = (info["lat_deg"], info["lon_deg"], info["heading_deg"])
        self._pending.append(self._aircraft[:2])

    def render(self) -> np.ndarray:
        if self._pending:
            track = ([self._last] if self._last is not None else []) + self._pending
            raster.polyline(
                self._canvas, *self.bounds.to_pixels(*np.array(track).T), COLORS["track"], width=2
            )
            self._last, self._pending = self._pending[-1], []
        frame = self._canvas.copy()
        self._draw_aircraft(frame, *self._aircraft)
        return frame

    def _draw_aircraft(self, frame: np.ndarray, lat: float, lon: float, heading_deg: float) -> None:
        col, row = (float(v) for v in self.bounds.to_pixels(lat, lon))
        if not (math.isfinite(col) and math.isfinite(row)):
            return
        # Pinned inside the frame: an aircraft that left the view is drawn on the edge it crossed.
        col = min(max(col, 0.5), self.bounds.width - 0.5)
        row = min(max(row, 0.5), self.bounds.height - 0.5)
        h, size = math.radians(heading_deg), self.marker_px
        ac, ar = math.sin(h), -math.cos(h)  # ahead, in (column, row): north up, rows grow southwards
        nose_c, nose_r = col + 0.6 * size * ac, row + 0.6 * size * ar
        tail_c, tail_r = col - 0.4 * size * ac, row - 0.4 * size * ar
        wing_c, wing_r = -0.35 * size * ar, 0.35 * size * ac  # half the tail's width, across the heading
        raster.triangle(
            frame,
            np.array(
                [[nose_c, nose_r], [tail_c + wing_c, tail_r + wing_r], [tail_c - wing_c, tail_r - wing_r]]
            ),
            COLORS["aircraft"],
        )
        ahead = np.linspace(0.0, 0.9 * size, 2 * math.ceil(size))  # the heading line, from the nose on
        raster.points(frame, nose_c + ac * ahead, nose_r + ar * ahead, COLORS["aircraft"])

    def close(self) -> None:
        """Nothing to release."""
