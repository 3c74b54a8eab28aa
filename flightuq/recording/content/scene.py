"""The static scene: detectors with their range rings, the turbulence zones (discs ringed and coloured by
severity), the goal line and the start, on the map and in local metres, and the scenario and local frame
as recording properties."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun_bindings

from flightuq.episodes.wind import zone_label
from flightuq.recording.content import colors, paths
from flightuq.recording.content.canvas import Canvas
from flightuq.recording.content.geometry import LocalFrame, geodesic_circle
from flightuq.recording.transport import columns as fast
from flightuq.scenario import Scenario


def scene_frame(scenario: Scenario) -> LocalFrame:
    """The local east/north frame, centred on the start area."""
    return LocalFrame(float(np.mean(scenario.start.lat_deg)), float(np.mean(scenario.start.lon_deg)))


@dataclass(frozen=True)
class Scene:
    """The scenario's static scene, drawn in the canvas's local frame."""

    scenario: Scenario

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        if canvas.frame is None:
            raise ValueError("the scene needs the canvas's local frame")
        batch = fast.RowBatch(None)
        for entity, columns in _scene_rows(self.scenario, canvas.frame):
            batch.add(entity, columns)
        return [batch]


def _goal_line(scenario: Scenario, det_lat: np.ndarray, det_lon: np.ndarray) -> np.ndarray:
    """(n, 2) lat/lon samples along the goal line, spanning the scene with a 1 deg margin."""
    lats = np.r_[det_lat, scenario.start.lat_deg]
    lons = np.r_[det_lon, scenario.start.lon_deg]
    if scenario.goal.line == "meridian":
        along = np.linspace(lats.min() - 1.0, lats.max() + 1.0, 50)
        return np.c_[along, np.full_like(along, scenario.goal.at_deg)]
    along = np.linspace(lons.min() - 1.0, lons.max() + 1.0, 50)
    return np.c_[np.full_like(along, scenario.goal.at_deg), along]


# The scene's static rows per scenario (its resolved JSON) and frame, converted by the SDK once per process.
_SCENES: dict[tuple[str, float, float], list[tuple[str, list[fast.Column]]]] = {}


def _scene_rows(scenario: Scenario, frame: LocalFrame) -> list[tuple[str, list[fast.Column]]]:
    resolved = json.dumps(scenario.to_dict())
    key = (resolved, frame.ref_lat_deg, frame.ref_lon_deg)
    if key not in _SCENES:
        properties = [
            (
                rerun_bindings.new_property_entity_path(["local_frame"]),
                rr.AnyValues(ref_lat_deg=frame.ref_lat_deg, ref_lon_deg=frame.ref_lon_deg),
            ),
            (
                rerun_bindings.new_property_entity_path(["scenario"]),
                rr.AnyValues(name=scenario.name, resolved=resolved),
            ),
        ]
        _SCENES[key] = [(entity, fast.as_row(row)) for entity, row in [*properties, *_scene(scenario, frame)]]
    return _SCENES[key]


def _rings(
    entity: str, frame: LocalFrame, circles: list[tuple[float, float, float]], ring_colors: list[colors.RGBA]
) -> list[tuple[str, Any]]:
    """Geodesic circles (lat, lon, radius m) on the map and in local metres, at `<view>/<entity>/rings`."""
    rings = [geodesic_circle(lat, lon, radius) for lat, lon, radius in circles]
    return [
        (
            f"{paths.MAP}/{entity}/rings",
            rr.GeoLineStrings(lat_lon=rings, colors=ring_colors, radii=rr.Radius.ui_points(1.5)),
        ),
        (
            f"{paths.LOCAL_ENU}/{entity}/rings",
            rr.LineStrips2D(
                [frame.to_local(r[:, 0], r[:, 1]) for r in rings],
                colors=ring_colors,
                radii=rr.Radius.ui_points(1.5),
            ),
        ),
    ]


def _turbulence_zones(scenario: Scenario, frame: LocalFrame) -> list[tuple[str, Any]]:
    """Each zone as a translucent disc of its radius (metres on both views), ringed, coloured by severity
    and labelled with its name in local metres; nothing in a scenario without zones."""
    zones = scenario.turbulence_zones
    if not zones:
        return []
    lat = np.array([z.lat_deg for z in zones])
    lon = np.array([z.lon_deg for z in zones])
    radius = np.array([z.radius_m for z in zones], dtype=np.float32)
    fill = [colors.turbulence_color(z.severity, colors.ZONE_FILL_ALPHA) for z in zones]
    entity = paths.TURBULENCE_ZONES
    return [
        (f"{paths.MAP}/{entity}", rr.GeoPoints(lat_lon=np.c_[lat, lon], radii=radius, colors=fill)),
        (
            f"{paths.LOCAL_ENU}/{entity}",
            rr.Points2D(
                frame.to_local(lat, lon), radii=radius, colors=fill, labels=[zone_label(z) for z in zones]
            ),
        ),
        *_rings(
            entity,
            frame,
            [(z.lat_deg, z.lon_deg, z.radius_m) for z in zones],
            [colors.turbulence_color(z.severity) for z in zones],
        ),
    ]


def _scene(scenario: Scenario, frame: LocalFrame) -> list[tuple[str, Any]]:
    """(entity, archetype) of every static scene element."""
    start_lat, start_lon = frame.ref_lat_deg, frame.ref_lon_deg
    det_lat = np.array([d.lat_deg for d in scenario.detectors])
    det_lon = np.array([d.lon_deg for d in scenario.detectors])
    labels = [f"detector {i} (range {d.range_m / 1000:g} km)" for i, d in enumerate(scenario.detectors)]
    # Rings where p_d = exp(-(d / range)^2) is 37 % (d = range) and 1.8 % (d = 2 range).
    circles, ring_colors = [], []
    for d in scenario.detectors:
        for k, color in zip((1.0, 2.0), colors.RANGE_RING_COLORS, strict=True):
            circles.append((d.lat_deg, d.lon_deg, k * d.range_m))
            ring_colors.append(color)
    goal = _goal_line(scenario, det_lat, det_lon)
    return [
        # Rerun's 2D views draw +y downwards; flipping y keeps the data in (east, north) with north up.
        (paths.LOCAL_ENU, rr.Transform3D(scale=[1.0, -1.0, 1.0])),
        (
            f"{paths.MAP}/detectors",
            rr.GeoPoints(
                lat_lon=np.c_[det_lat, det_lon], radii=rr.Radius.ui_points(8.0), colors=colors.DETECTOR_COLOR
            ),
        ),
        (
            f"{paths.LOCAL_ENU}/detectors",
            rr.Points2D(
                frame.to_local(det_lat, det_lon),
                labels=labels,
                radii=rr.Radius.ui_points(8.0),
                colors=colors.DETECTOR_COLOR,
            ),
        ),
        *_rings("detectors", frame, circles, ring_colors),
        *_turbulence_zones(scenario, frame),
        (
            f"{paths.MAP}/goal",
            rr.GeoLineStrings(lat_lon=[goal], colors=colors.GOAL_COLOR, radii=rr.Radius.ui_points(3.0)),
        ),
        (
            f"{paths.LOCAL_ENU}/goal",
            rr.LineStrips2D(
                [frame.to_local(goal[:, 0], goal[:, 1])],
                colors=colors.GOAL_COLOR,
                labels=["goal"],
                radii=rr.Radius.ui_points(3.0),
            ),
        ),
        (
            f"{paths.MAP}/start",
            rr.GeoPoints(
                lat_lon=[[start_lat, start_lon]], colors=colors.START_COLOR, radii=rr.Radius.ui_points(6.0)
            ),
        ),
        (
            f"{paths.LOCAL_ENU}/start",
            rr.Points2D(
                [[0.0, 0.0]], colors=colors.START_COLOR, labels=["start"], radii=rr.Radius.ui_points(6.0)
            ),
        ),
    ]
