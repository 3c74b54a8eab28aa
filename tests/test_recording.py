"""Recordings read back with rerun.chunk.RrdReader (via tests/support/readback.py) and `rerun rrd verify`."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import socket

import numpy as np
import pyproj
import pytest
from support.readback import Recording, same_content
from support.synthetic import synthetic_episode, synthetic_field

from flightuq.episodes.episode import FLIGHT_SERIES, Episode, SwitchEvent
from flightuq.errors import ConfigError
from flightuq.recording import (
    CompareRecorder,
    FlightRecorder,
    TrainingRecorder,
    check_connect_url,
    has_footer,
    partial_path,
    verify,
)
from flightuq.recording.content import colors
from flightuq.recording.content.geometry import LocalFrame
from flightuq.recording.transport import placement
from flightuq.recording.transport.child import _EXITING, _reap
from flightuq.scenario import TurbulenceZone, Wind, load_scenario

GEOD = pyproj.Geod(ellps="WGS84")
STEP_COLUMNS = FLIGHT_SERIES  # every per-state array an episode can carry but the weather


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


@pytest.fixture(scope="module")
def trace(scenario):
    tr = synthetic_episode(scenario, 180, seed=3)
    assert len(tr.switch_events()) >= 3  # the seed must give a few controller switches to check
    return tr


def rows_of(trace: Episode) -> list[dict]:
    """The episode as `add_step` keyword arguments, one dict per state."""
    return [
        {k: getattr(trace, k)[i].item() for k in STEP_COLUMNS}
        | {"reward_terms": {name: float(v[i]) for name, v in trace.reward_terms.items()}}
        for i in range(len(trace))
    ]


def assert_verifies(path):
    ok, output = verify(path)
    assert ok, output


def test_episode_track_series_and_state_read_back(tmp_path, scenario, trace):
    path = tmp_path / "episodes.rrd"
    with FlightRecorder(path, recording_id="run-a", scenario=scenario, map_track_every=40) as rec:
        key = rec.log_episode(2, trace)
    assert key == "ep0002"
    assert path.exists() and not partial_path(path).exists() and has_footer(path)
    assert_verifies(path)

    r = Recording(path)
    assert r.recording_id == "run-a" and r.application_id == "flightuq"
    steps, points = r.points("/map/aircraft/ep0002")
    np.testing.assert_array_equal(steps, trace.step)
    np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    _, colors_logged = r.rows("/map/aircraft/ep0002", "GeoPoints:colors")
    green = np.uint32(int.from_bytes(bytes(colors.CONTROLLER_COLORS["policy"]), "big"))
    assert [c[0] == green for c in colors_logged] == list(trace.controller == "policy")

    # Simulated time is a duration timeline in seconds.
    sim_t, u_e = r.scalars("/series/u_e/ep0002", timeline="sim_time")
    np.testing.assert_allclose(sim_t, trace.sim_time_s)
    np.testing.assert_array_equal(u_e, trace.u_e)
    # Every numeric per-state series of the episode is drawn.
    for quantity in (
        q for q in FLIGHT_SERIES if q not in {"step", "sim_time_s", "lat_deg", "lon_deg", "controller"}
    ):
        _, values = r.scalars(f"/series/{quantity}/ep0002")
        np.testing.assert_array_equal(values, getattr(trace, quantity), err_msg=quantity)
        _, names = r.rows(f"/series/{quantity}/ep0002", "SeriesLines:names", timeline=None)
        assert names == (
            [[f"{quantity} ep0002"]]
            if quantity in {"u_e", "u_a", "u_e_norm", "u_a_norm", "threshold"}
            else []
        )  # one-quantity views colour their lines in the blueprint

    # Local metres: the same positions projected around the start; the last map track is the whole flight.
    frame = LocalFrame(0.0, 3.0)
    _, local = r.points("/local/enu/aircraft/ep0002", "Points2D:positions")
    np.testing.assert_allclose(np.vstack(local), frame.to_local(trace.lat_deg, trace.lon_deg), atol=0.05)
    track_steps, tracks = r.strips("/map/tracks/ep0002")
    assert track_steps[-1] == trace.step[-1]
    assert list(track_steps[:-1]) == [40, 80, 120, 160]
    final = tracks[-1]
    joined = np.vstack([final[0]] + [s[1:] for s in final[1:]])  # strips share their joining points
    np.testing.assert_array_equal(joined, np.c_[trace.lat_deg, trace.lon_deg])
    assert len(final) == len(trace.switch_events()) + 1
    _, strip_colors = r.rows("/map/tracks/ep0002", "GeoLineStrings:colors")
    first_controllers = [trace.controller[0]] + [e.to_controller for e in trace.switch_events()]
    assert strip_colors[-1] == [
        int.from_bytes(bytes(colors.controller_color(m)), "big") for m in first_controllers
    ]

    # Controller state timeline: one row per change, coloured lanes configured.
    state_steps, states = r.rows("/controller/ep0002", "StateChange:state")
    changes = [0] + [e.step for e in trace.switch_events()]
    assert list(state_steps) == changes
    assert [s[0] for s in states] == [str(trace.controller[i]) for i in changes]
    _, config = r.rows("/controller/ep0002", "StateConfiguration:values", timeline=None)
    assert config[-1] == ["heuristic", "policy"]  # the names that occur


def test_reward_terms_are_plotted_beside_the_reward(tmp_path, scenario, trace):
    terms = dict(trace.reward_terms)
    np.testing.assert_allclose(sum(terms.values()), trace.reward)  # the synthetic terms add up
    path = tmp_path / "terms.rrd"
    with FlightRecorder(path, recording_id="terms", scenario=scenario) as rec:
        rec.log_episode(0, trace)
    r = Recording(path)
    for term, values in terms.items():
        steps, logged = r.scalars(f"/series/reward_terms/{term}/ep0000", timeline="sim_time")
        np.testing.assert_allclose(steps, trace.sim_time_s)
        np.testing.assert_array_equal(logged, values, err_msg=term)
        _, line_colors = r.rows(f"/series/reward_terms/{term}/ep0000", "SeriesLines:colors", timeline=None)
        assert line_colors == [[int.from_bytes(bytes(colors.reward_term_color(term)), "big")]]
    assert colors.reward_term_color("heading") != colors.reward_term_color("detection_penalty")
    views = {v.name: v for v in r.views()}
    assert views["Reward per term"].kind == "TimeSeries" and "Reward" in views


def test_track_and_lane_are_coloured_by_controller_name(tmp_path, scenario, trace):
    names = np.array(
        ["policy"] * 40 + ["descend-uncertainty"] * 40 + ["baseline"] * 50 + ["hold-heading"] * 50
    )
    episode = dataclasses.replace(trace, controller=names, events=None)
    path = tmp_path / "controllers.rrd"
    with FlightRecorder(path, recording_id="controllers", scenario=scenario) as rec:
        rec.log_episode(0, episode)
    r = Recording(path)
    _, logged = r.rows("/map/aircraft/ep0000", "GeoPoints:colors")
    by_name = {str(n): int(c[0]) for n, c in zip(names, logged, strict=True)}

    def packed(rgba):
        return int.from_bytes(bytes(rgba), "big")

    assert by_name["policy"] == packed(colors.POLICY_COLOR)
    assert by_name["baseline"] == packed(colors.BASELINE_COLOR)
    contingencies = {by_name["descend-uncertainty"], by_name["hold-heading"]}
    assert contingencies <= {packed(c) for c in colors.CONTINGENCY_COLORS}
    assert packed(colors.controller_color("heuristic")) == packed((150, 70, 200, 255))  # the usual purple
    _, config = r.rows("/controller/ep0000", "StateConfiguration:values", timeline=None)
    _, config_colors = r.rows("/controller/ep0000", "StateConfiguration:colors", timeline=None)
    assert config[-1] == ["baseline", "descend-uncertainty", "hold-heading", "policy"]  # the names that occur
    assert config_colors[-1] == [by_name[n] for n in config[-1]]
    _, states = r.rows("/controller/ep0000", "StateChange:state")
    assert [s[0] for s in states] == ["policy", "descend-uncertainty", "baseline", "hold-heading"]


def test_static_scene_detector_rings_goal_and_start(tmp_path, scenario):
    path = tmp_path / "scene.rrd"
    with FlightRecorder(path, recording_id="scene", scenario=scenario):
        pass
    r = Recording(path)
    _, detectors = r.points("/map/detectors", timeline=None)
    det = scenario.detectors[0]
    np.testing.assert_array_equal(detectors[-1], [[det.lat_deg, det.lon_deg]])
    _, rings = r.strips("/map/detectors/rings", timeline=None)
    assert len(rings[-1]) == 2
    for ring, k in zip(rings[-1], (1.0, 2.0), strict=True):  # p_d = 37 % and 1.8 % rings
        _, _, dist = GEOD.inv(
            np.full(len(ring), det.lon_deg), np.full(len(ring), det.lat_deg), ring[:, 1], ring[:, 0]
        )
        np.testing.assert_allclose(dist, k * det.range_m, rtol=1e-9)
    _, goal = r.strips("/map/goal", timeline=None)
    assert set(goal[-1][0][:, 1]) == {scenario.goal.at_deg}  # the meridian lon = 0
    _, start = r.points("/map/start", timeline=None)
    np.testing.assert_array_equal(start[-1], [[0.0, 3.0]])
    _, local_start = r.points("/local/enu/start", "Points2D:positions", timeline=None)
    np.testing.assert_array_equal(local_start[-1], [[0.0, 0.0]])
    props = r.properties()
    assert (props["local_frame:ref_lat_deg"], props["local_frame:ref_lon_deg"]) == (0.0, 3.0)
    assert r.entities("/map/turbulence") == r.entities("/local/enu/turbulence") == []  # none in paper


def test_turbulence_zones_and_each_episodes_wind_arrow_read_back(tmp_path, scenario, trace):
    zones = (TurbulenceZone(0.3, 1.5, 30_000.0, 6), TurbulenceZone(-0.5, 2.0, 20_000.0, 3))
    stormy = dataclasses.replace(scenario, wind=Wind((5.0, 20.0), (0.0, 360.0)), turbulence_zones=zones)
    n = len(trace)
    # Episode 0 in a 10 m/s wind blowing towards 126.87 deg (from 306.87), episode 1 in still air.
    windy = dataclasses.replace(
        trace,
        wind_north_mps=np.full(n, -6.0),
        wind_east_mps=np.full(n, 8.0),
        track_deg=trace.heading_deg + 3.0,
        drift_deg=np.full(n, 3.0),
        turbulence_level=np.arange(n) % 7,
    )
    path = tmp_path / "weather.rrd"
    with FlightRecorder(path, recording_id="weather", scenario=stormy) as rec:
        rec.log_episode(0, windy)
        rec.log_episode(1, trace)
    r = Recording(path)
    frame = LocalFrame(0.0, 3.0)
    centres = np.array([[z.lat_deg, z.lon_deg] for z in zones])

    # Zones: translucent discs of their radius in metres on both views, coloured and labelled by severity.
    _, discs = r.points("/map/turbulence", timeline=None)
    np.testing.assert_array_equal(discs[-1], centres)
    _, radii = r.rows("/map/turbulence", "GeoPoints:radii", timeline=None)
    assert radii[-1] == [30_000.0, 20_000.0]
    _, fill = r.rows("/map/turbulence", "GeoPoints:colors", timeline=None)
    assert fill[-1] == [
        int.from_bytes(bytes(colors.turbulence_color(level, colors.ZONE_FILL_ALPHA)), "big")
        for level in (6, 3)
    ]
    assert colors.turbulence_color(6) != colors.turbulence_color(3)
    _, local_discs = r.points("/local/enu/turbulence", "Points2D:positions", timeline=None)
    np.testing.assert_allclose(local_discs[-1], frame.to_local(centres[:, 0], centres[:, 1]), atol=0.05)
    _, labels = r.rows("/local/enu/turbulence", "Points2D:labels", timeline=None)
    assert labels[-1] == ["severe turbulence (30 km)", "light turbulence (20 km)"]
    _, local_radii = r.rows("/local/enu/turbulence", "Points2D:radii", timeline=None)
    assert local_radii[-1] == [30_000.0, 20_000.0]
    _, rings = r.strips("/map/turbulence/rings", timeline=None)
    for ring, z in zip(rings[-1], zones, strict=True):
        _, _, dist = GEOD.inv(
            np.full(len(ring), z.lon_deg), np.full(len(ring), z.lat_deg), ring[:, 1], ring[:, 0]
        )
        np.testing.assert_allclose(dist, z.radius_m, rtol=1e-9)
    _, local_rings = r.strips("/local/enu/turbulence/rings", "LineStrips2D:strips", timeline=None)
    for ring, z in zip(local_rings[-1], zones, strict=True):  # the frame's own projection of the map ring
        ring_geo = frame.to_geo(ring[:, 0], ring[:, 1])
        _, _, dist = GEOD.inv(
            np.full(len(ring), z.lon_deg), np.full(len(ring), z.lat_deg), ring_geo[:, 1], ring_geo[:, 0]
        )
        np.testing.assert_allclose(dist, z.radius_m, rtol=1e-6)

    # The wind: an arrow from the episode's start to where 10 m/s carries the air in an hour (36 km).
    start = windy.lat_deg[0], windy.lon_deg[0]
    tip_lon, tip_lat, _ = GEOD.fwd(start[1], start[0], np.degrees(np.arctan2(8.0, -6.0)), 36_000.0)
    _, strips = r.strips("/map/wind/ep0000", timeline=None)
    shaft, head = strips[-1]
    np.testing.assert_allclose(shaft, [start, (tip_lat, tip_lon)], rtol=0, atol=1e-9)
    np.testing.assert_allclose(head[1], (tip_lat, tip_lon), rtol=0, atol=1e-9)
    _, origins = r.points("/local/enu/wind/ep0000", "Arrows2D:origins", timeline=None)
    _, vectors = r.points("/local/enu/wind/ep0000", "Arrows2D:vectors", timeline=None)
    np.testing.assert_allclose(origins[-1], frame.to_local(*start), atol=0.05)
    np.testing.assert_allclose(origins[-1] + vectors[-1], frame.to_local(tip_lat, tip_lon), atol=0.05)
    assert np.hypot(*vectors[-1][0]) == pytest.approx(36_000.0, rel=1e-3)  # near the frame's centre
    _, labels = r.rows("/local/enu/wind/ep0000", "Arrows2D:labels", timeline=None)
    assert labels[-1] == ["wind 10 m/s from 307° (arrow: 1 h of drift)"]
    assert r.entities("/map/wind/") == ["/map/wind/ep0000"]  # still air draws no arrow

    # Drift and turbulence level as time series beside the heading.
    _, drift = r.scalars("/series/drift_deg/ep0000")
    np.testing.assert_array_equal(drift, windy.drift_deg)
    _, level = r.scalars("/series/turbulence_level/ep0000")
    np.testing.assert_array_equal(level, np.arange(n) % 7)
    assert r.entities("/series/drift_deg/ep0001") == []  # the episode without the series
    assert_verifies(path)


def test_parallel_goal_and_constant_field(tmp_path, scenario):
    from flightuq.scenario import parse_scenario

    data = scenario.to_dict()
    data["goal"] = {"line": "parallel", "at_deg": 1.0, "direction": "north"}
    path = tmp_path / "parallel.rrd"
    with FlightRecorder(path, recording_id="p", scenario=parse_scenario(data)) as rec:
        rec.log_field("flat", np.arange(3.0), np.arange(4.0), np.full((3, 4), 0.5))
    r = Recording(path)
    _, goal = r.strips("/map/goal", timeline=None)
    line = goal[-1][0]
    assert set(line[:, 0]) == {1.0}  # constant latitude, across the scene (lon 1.5 .. 3) with a margin
    assert (line[:, 1].min(), line[:, 1].max()) == (0.5, 4.0)
    _, images = r.images("/fields/flat", timeline=None)  # no step given: the field holds for the run
    np.testing.assert_array_equal(images[0], np.full((3, 4), 0.5, dtype=np.float32))
    assert_verifies(path)


def test_local_frame_is_east_north_metres():
    frame = LocalFrame(10.0, 20.0)
    lon_e, lat_e, _ = GEOD.fwd(20.0, 10.0, 90.0, 25_000.0)
    lon_n, lat_n, _ = GEOD.fwd(20.0, 10.0, 0.0, 40_000.0)
    np.testing.assert_allclose(
        frame.to_local([lat_e, lat_n], [lon_e, lon_n]), [[25_000, 0], [0, 40_000]], atol=1e-3
    )
    np.testing.assert_allclose(frame.to_geo([25_000.0], [0.0]), [[lat_e, lon_e]], atol=1e-9)


def test_switch_events_passed_in_are_logged_with_their_values(tmp_path, scenario, trace):
    events = [
        SwitchEvent(5, 100.0, "policy", "heuristic", {"u_e": 0.91, "threshold": 0.6}, 0.25, 2.5, "u_e high"),
        SwitchEvent(42, 840.0, "heuristic", "policy", {"u_e": 0.12, "threshold": 0.6}),
    ]
    explicit = Episode(
        **{k: getattr(trace, k) for k in STEP_COLUMNS},
        outcome="detected",
        events=events,
        failure="JSBSim diverged",
    )
    path = tmp_path / "switches.rrd"
    with FlightRecorder(path, recording_id="run-b", scenario=scenario) as rec:
        rec.log_episode(0, explicit)
    logs = Recording(path).text_logs("/events/ep0000")
    switches = [e for e in logs if e["event"] == "switch"]
    assert [
        (e["step"], e["from_controller"], e["to_controller"], e["u_e"], e["threshold"]) for e in switches
    ] == [(5, "policy", "heuristic", 0.91, 0.6), (42, "heuristic", "policy", 0.12, 0.6)]
    assert switches[0]["text"] == (
        "switch decision 5 at 0.250°, 2.500°: policy -> heuristic (u_e=0.91, threshold=0.6) — u_e high"
    )
    assert (switches[0]["lat_deg"], switches[0]["lon_deg"], switches[0]["reason"]) == (0.25, 2.5, "u_e high")
    assert switches[1]["text"] == "switch decision 42: heuristic -> policy (u_e=0.12, threshold=0.6)"
    assert "reason" not in switches[1] and "lat_deg" not in switches[1]
    outcome = [e for e in logs if e["event"] == "outcome"]
    assert [(e["step"], e["outcome"], e["level"]) for e in outcome] == [(179, "detected", "WARN")]
    notes = [(e["step"], e["text"], e["level"]) for e in logs if e["event"] == "note"]
    assert notes == [(179, "failure: JSBSim diverged", "ERROR")]


def test_buffered_steps_match_the_trace_across_flushes(tmp_path, scenario, trace):
    path = tmp_path / "buffered.rrd"
    with (
        FlightRecorder(path, recording_id="run-c", scenario=scenario) as rec,
        rec.episode(1, flush_every=7) as ep,
    ):
        for row in rows_of(trace):
            ep.add_step(**row)
        ep.finish("success")
    r = Recording(path)
    _, points = r.points("/map/aircraft/ep0001")
    np.testing.assert_array_equal(np.vstack(points), np.c_[trace.lat_deg, trace.lon_deg])
    _, reward = r.scalars("/series/reward/ep0001")
    np.testing.assert_array_equal(reward, trace.reward)
    for term, values in trace.reward_terms.items():
        steps, logged = r.scalars(f"/series/reward_terms/{term}/ep0001")
        np.testing.assert_array_equal(steps, trace.step)
        np.testing.assert_array_equal(logged, values, err_msg=term)
        _, names = r.rows(f"/series/reward_terms/{term}/ep0001", "SeriesLines:names", timeline=None)
        assert names == [[f"{term} ep0001"]]  # styled once, in the first block
    # Segments join consecutive decisions, also where a flush split the episode.
    seg_steps, segments = r.rows("/local/enu/tracks/ep0001", "LineStrips2D:strips")
    np.testing.assert_array_equal(seg_steps, trace.step[1:])
    local = LocalFrame(0.0, 3.0).to_local(trace.lat_deg, trace.lon_deg)
    starts = np.array([s[0][0] for s in segments])
    ends = np.array([s[0][1] for s in segments])
    np.testing.assert_allclose(starts, local[:-1], atol=0.05)
    np.testing.assert_allclose(ends, local[1:], atol=0.05)
    # Switches found from controller changes while stepping, with that step's values and position (the
    # same text as the episode's own events); the outcome last.
    logs = r.text_logs("/events/ep0001")
    expected = trace.switch_events()
    switches = [e for e in logs if e["event"] == "switch"]
    assert [(e["step"], e["from_controller"], e["to_controller"]) for e in switches] == [
        (e.step, e.from_controller, e.to_controller) for e in expected
    ]
    assert [e["u_e_norm"] for e in switches] == [e.values["u_e_norm"] for e in expected]
    assert [e["text"] for e in switches] == [f"switch {e.describe()}" for e in expected]
    assert [(e["lat_deg"], e["lon_deg"]) for e in switches] == [(e.lat_deg, e.lon_deg) for e in expected]
    assert logs[-1]["outcome"] == "success"
    state_steps, _ = r.rows("/controller/ep0001", "StateChange:state")
    assert list(state_steps) == [0] + [e.step for e in expected]


def test_a_series_given_on_some_steps_only_is_one_clear_error(tmp_path, scenario, trace):
    path = tmp_path / "gaps.rrd"
    rows = rows_of(trace)
    with FlightRecorder(path, recording_id="gaps", scenario=scenario, offload=False) as rec:
        ep = rec.episode(3)
        for i, row in enumerate(rows[:10]):
            ep.add_step(**(row | {"u_e": None} if i == 4 else row))
        with pytest.raises(ValueError, match=r"^episode ep0003: 'u_e' is given on some steps only$"):
            ep.flush()
        for row in rows[10:20]:  # the block in error is dropped; the episode goes on
            ep.add_step(**row)
        ep.finish("success")
    steps, _ = Recording(path).points("/map/aircraft/ep0003")
    np.testing.assert_array_equal(steps, trace.step[10:20])


@pytest.mark.parametrize("lat_order", ["south_to_north", "north_to_south"])
def test_field_image_is_north_up(tmp_path, scenario, lat_order):
    lat, lon, values = synthetic_field(scenario, (9, 13))
    if lat_order == "north_to_south":
        lat, values = lat[::-1], values[::-1]
    path = tmp_path / "field.rrd"
    with FlightRecorder(path, recording_id="run-d", scenario=scenario) as rec:
        rec.log_field("u_e", lat, lon, values, step=12, sim_time_s=240.0)
    r = Recording(path)
    steps, images = r.images("/fields/u_e")
    assert list(steps) == [12]
    north_first = values if lat_order == "north_to_south" else values[::-1]
    np.testing.assert_array_equal(images[0], north_first.astype(np.float32))
    assert images[0][0, 0] == np.float32(values[np.argmax(lat), 0])  # top-left = north-west corner
    # The same field as points on the map, coloured by value (brightest where the value is largest).
    _, points = r.points("/map/fields/u_e")
    _, point_colors = r.rows("/map/fields/u_e", "GeoPoints:colors")
    top = points[0][int(np.argmax(north_first.ravel()))]
    assert tuple(top) == (lat[np.argmax(values.max(axis=1))], lon[np.argmax(values.max(axis=0))])
    assert point_colors[0][int(np.argmax(north_first.ravel()))] == int.from_bytes(
        bytes([253, 231, 37, 255]), "big"
    )


def test_field_shape_mismatch_is_one_clear_error(tmp_path, scenario):
    with (
        FlightRecorder(tmp_path / "bad.rrd", recording_id="run-e", scenario=scenario) as rec,
        pytest.raises(ValueError, match=r"field 'u_a': values must have shape .* = \(3, 4\) .* got \(4, 3\)"),
    ):
        rec.log_field("u_a", np.arange(3.0), np.arange(4.0), np.zeros((4, 3)))


def test_stored_blueprints_hold_the_expected_views(tmp_path, scenario, trace):
    with FlightRecorder(tmp_path / "f.rrd", recording_id="f", scenario=scenario) as rec:
        rec.log_episode(0, trace)
    with CompareRecorder(tmp_path / "c.rrd", recording_id="c", scenario=scenario) as rec:
        rec.log_comparison(0, {"kinematic": trace, "jsbsim": trace})
    with TrainingRecorder(tmp_path / "t.rrd", recording_id="t") as rec:
        rec.log_metrics(0, u_e=1.0)
    flight = {(v.kind, v.origin) for v in Recording(tmp_path / "f.rrd").views()}
    assert flight == {
        ("Map", "/map"),
        ("2D", "/local"),
        ("2D", "/fields"),
        ("TimeSeries", "/series"),
        ("StateTimeline", "/controller"),
        ("TextLog", "/events"),
    }
    names = {v.name for v in Recording(tmp_path / "f.rrd").views()}
    assert {"Heading (deg)", "Drift, track - heading (deg)", "Turbulence level (MIL-F-8785C)"} <= names
    compare = {(v.kind, v.origin) for v in Recording(tmp_path / "c.rrd").views()}
    assert compare == flight | {("TimeSeries", "/series/divergence_m")}
    training = {(v.kind, v.origin) for v in Recording(tmp_path / "t.rrd").views()}
    assert {
        ("TimeSeries", f"/train/{g}") for g in ("uncertainty", "loss", "alpha", "success", "throughput")
    } <= training
    assert {("2D", "/fields"), ("Map", "/map")} <= training
    for name in ("f.rrd", "c.rrd", "t.rrd"):
        assert_verifies(tmp_path / name)


def test_training_metrics_and_field_snapshots(tmp_path, scenario):
    path = tmp_path / "train.rrd"
    lat, lon, values = synthetic_field(scenario, (5, 6))
    with TrainingRecorder(path, recording_id="train-1", scenario=scenario, flush_every=3) as rec:
        for step in range(0, 1000, 100):
            rec.log_metrics(
                step,
                {"u_e": step / 1000, "loss_critic": 2.0 - step / 1000},
                alpha=0.2,
                lambda_e=None if step < 500 else 0.5,
                success_rate=None if step % 200 else step / 2000,
                steps_per_s=123.0,
            )
            if step in (300, 900):
                rec.log_field("u_e", lat, lon, values * step, train_step=step)
    r = Recording(path)
    t, u_e = r.scalars("/train/uncertainty/u_e", timeline="train_step")
    np.testing.assert_array_equal(t, np.arange(0, 1000, 100))
    np.testing.assert_allclose(u_e, t / 1000)
    t, lam = r.scalars("/train/uncertainty/lambda_e", timeline="train_step")
    assert list(t) == [500, 600, 700, 800, 900] and set(lam) == {0.5}
    t, success = r.scalars("/train/success/success_rate", timeline="train_step")
    assert list(t) == [0, 200, 400, 600, 800]
    np.testing.assert_allclose(success, t / 2000)
    _, loss = r.scalars("/train/loss/loss_critic", timeline="train_step")
    np.testing.assert_allclose(loss, 2.0 - np.arange(0, 1000, 100) / 1000)
    assert "/train/alpha/alpha" in r.entities() and "/train/throughput/steps_per_s" in r.entities()
    t, images = r.images("/fields/u_e", timeline="train_step")
    assert list(t) == [300, 900]
    np.testing.assert_allclose(images[1], (values * 900)[::-1], rtol=1e-6)
    assert "/map/detectors" in r.entities()  # the scene is drawn under the fields


def test_compare_logs_both_tracks_and_their_divergence(tmp_path, scenario, trace):
    other = synthetic_episode(scenario, 150, seed=4)
    path = tmp_path / "compare.rrd"
    with CompareRecorder(path, recording_id="cmp", scenario=scenario) as rec:
        returned = rec.log_comparison(0, {"kinematic": trace, "jsbsim": other})
    r = Recording(path)
    for name, tr, color in (
        ("kinematic", trace, colors.BACKEND_COLORS[0]),
        ("jsbsim", other, colors.BACKEND_COLORS[1]),
    ):
        _, points = r.points(f"/map/aircraft/{name}/ep0000")
        np.testing.assert_array_equal(np.vstack(points), np.c_[tr.lat_deg, tr.lon_deg])
        _, track_colors = r.rows(f"/map/tracks/{name}/ep0000", "GeoLineStrings:colors")
        assert set(track_colors[-1]) == {int.from_bytes(bytes(color), "big")}
    steps, divergence = r.scalars("/series/divergence_m/jsbsim_vs_kinematic/ep0000")
    _, _, expected = GEOD.inv(trace.lon_deg[:150], trace.lat_deg[:150], other.lon_deg, other.lat_deg)
    np.testing.assert_array_equal(steps, np.arange(150))
    np.testing.assert_allclose(divergence, expected, rtol=1e-12)
    np.testing.assert_allclose(returned["jsbsim"], expected, rtol=1e-12)
    assert divergence[0] == 0.0 and divergence[-1] > 1000.0


def test_exception_inside_the_recorder_still_finalises_the_file(tmp_path, scenario, trace):
    path = tmp_path / "crash.rrd"
    with (
        pytest.raises(RuntimeError, match="env blew up"),
        FlightRecorder(path, recording_id="crash", scenario=scenario) as rec,
    ):
        ep = rec.episode(0)
        for row in rows_of(trace)[:30]:
            ep.add_step(**row)
        raise RuntimeError("env blew up")
    assert has_footer(path) and not partial_path(path).exists()
    assert_verifies(path)
    r = Recording(path)
    _, points = r.points("/map/aircraft/ep0000")
    assert len(points) == 30  # buffered steps were sent on the way out
    assert r.text_logs("/events/ep0000")[-1]["outcome"] == "interrupted"
    run_log = r.text_logs("/events/run")
    assert [(e["text"], e["level"]) for e in run_log] == [
        ("run interrupted: RuntimeError: env blew up", "WARN")
    ]


def test_connect_urls(tmp_path, scenario):
    assert check_connect_url("9877") == "rerun+http://127.0.0.1:9877/proxy"
    assert check_connect_url("viewer.local:9000") == "rerun+http://viewer.local:9000/proxy"
    assert check_connect_url("rerun+http://10.0.0.2:9876/proxy") == "rerun+http://10.0.0.2:9876/proxy"
    with pytest.raises(ConfigError, match=r"^--rerun-connect: 'http://x:1/view' is not a Rerun viewer URL"):
        check_connect_url("http://x:1/view")
    with pytest.raises(ValueError, match="needs a file path, a viewer to connect to, or spawn=True"):
        FlightRecorder(None, recording_id="x", scenario=scenario)


@pytest.mark.parametrize("offload", [False, True])
def test_connecting_to_no_viewer_is_one_clear_error(tmp_path, scenario, offload):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(
        ConfigError, match=rf"^--rerun-connect: no Rerun viewer at rerun\+http://127.0.0.1:{port}/proxy"
    ):
        FlightRecorder(
            tmp_path / "x.rrd", recording_id="x", scenario=scenario, connect=str(port), offload=offload
        )
    assert not list(tmp_path.glob("*.rrd"))  # checked before anything is written or started


def test_same_inputs_give_the_same_recording(tmp_path, scenario, trace):
    def record(name, tr):
        with FlightRecorder(tmp_path / name, recording_id="same", scenario=scenario) as rec:
            rec.log_episode(0, tr)
            rec.log_field("u_e", *synthetic_field(scenario, (4, 5)), step=3)
        return tmp_path / name

    first, again = record("a.rrd", trace), record("b.rrd", trace)
    assert same_content(first, again)[0]
    other = record("c.rrd", synthetic_episode(scenario, len(trace), seed=4))
    assert not same_content(first, other)[0]


def test_fast_columns_equal_the_sdk_conversion():
    import rerun as rr

    from flightuq.recording.transport import columns as fast

    rng = np.random.default_rng(1)
    lat_lon, rgba = rng.random((7, 2)) * 90, rng.integers(0, 256, (7, 4)).astype(np.uint8)
    segments = rng.random((6, 2, 2)) * 1e5
    strips = [rng.random((k, 2)) for k in (4, 2, 5)]
    pairs = [
        (fast.geo_points(lat_lon, rgba), rr.GeoPoints.columns(positions=lat_lon, colors=rgba)),
        (fast.points2d(lat_lon, rgba), rr.Points2D.columns(positions=lat_lon, colors=rgba)),
        (fast.segments2d(segments, rgba[:6]), rr.LineStrips2D.columns(strips=segments, colors=rgba[:6])),
        (
            fast.geo_line_strings(strips, rgba[:3], -2.5, [1, 2]),
            rr.GeoLineStrings.columns(line_strings=strips, colors=rgba[:3], radii=[-2.5] * 3).partition(
                [1, 2]
            ),
        ),
        (fast.scalars(lat_lon[:, 0]), rr.Scalars.columns(scalars=lat_lon[:, 0])),
    ]
    for ours, sdk in pairs:
        ours, sdk = fast.component_columns(ours), list(sdk)
        assert [str(c.descriptor) for c in ours] == [str(c.descriptor) for c in sdk]
        for a, b in zip(ours, sdk, strict=True):
            assert a.as_arrow_array().type == b.as_arrow_array().type, str(a.descriptor)
            assert a.as_arrow_array().equals(b.as_arrow_array()), str(a.descriptor)


def record_everything(path, scenario, trace, *, offload):
    """Every kind of content, through the public API."""
    names = np.where(trace.controller == "heuristic", "descend-uncertainty", "baseline")
    others = dataclasses.replace(trace, controller=names, events=None, failure="env failed")
    with FlightRecorder(path, recording_id="same", scenario=scenario, offload=offload) as rec:
        rec.log_episode(0, trace)
        with rec.episode(1, flush_every=50) as ep:
            for row in rows_of(trace):
                ep.add_step(**row)
            ep.finish("success")
        rec.log_switch(1, SwitchEvent(5, 100.0, "policy", "heuristic", {"u_e": 0.5}, 0.1, 2.9, "u_e high"))
        rec.log_event(1, "a note", step=7, sim_time_s=140.0)
        rec.log_outcome(1, "success", step=179, sim_time_s=3580.0)
        rec.log_field("u_e", *synthetic_field(scenario, (4, 5)), step=3)
        rec.log_episode(2, others, label="others", color=colors.BACKEND_COLORS[1])
        ep = rec.episode(3, flush_every=30)
        for row in rows_of(others)[:100]:
            ep.add_step(**row)
        ep.log_switch(SwitchEvent(50, 1000.0, "baseline", "hold-heading", reason="operator"))
        ep.flush()
        ep.finish("timeout")  # everything was drawn already: the final track and outcome on their own
    return path


def test_offloaded_and_in_process_recordings_are_identical(tmp_path, scenario, trace):
    offloaded = record_everything(tmp_path / "offloaded.rrd", scenario, trace, offload=True)
    in_process = record_everything(tmp_path / "in_process.rrd", scenario, trace, offload=False)
    same, diff = same_content(offloaded, in_process)
    assert same, diff
    assert_verifies(offloaded)
    compared = []
    for offload in (True, False):
        path = tmp_path / f"compare_{offload}.rrd"
        with CompareRecorder(path, recording_id="cmp", scenario=scenario, offload=offload) as rec:
            other = synthetic_episode(scenario, len(trace), seed=4)
            rec.log_comparison(0, {"kinematic": trace, "jsbsim": other})
        compared.append(path)
    assert same_content(*compared)[0]


def test_offloading_is_asked_for(tmp_path, scenario):
    with FlightRecorder(tmp_path / "a.rrd", recording_id="a", scenario=scenario, offload=True) as rec:
        child = rec.recorder_pid
        assert child is not None and child != os.getpid()
        assert rec.frame.ref_lat_deg == LocalFrame(0.0, 3.0).ref_lat_deg
    with FlightRecorder(tmp_path / "b.rrd", recording_id="b", scenario=scenario, offload=False) as rec:
        assert rec.recorder_pid is None


def test_default_offload_follows_the_environment_and_the_free_cores(monkeypatch):
    for value, expected in (("on", True), ("1", True), ("off", False), ("0", False)):
        monkeypatch.setenv(placement.OFFLOAD_ENV, value)
        assert placement.default_offload() is expected
    monkeypatch.setenv(placement.OFFLOAD_ENV, "sometimes")
    with pytest.raises(
        ConfigError, match=r"FLIGHTUQ_RECORDER_PROCESS='sometimes': allowed values are auto, on, off"
    ):
        placement.default_offload()
    monkeypatch.setenv(placement.OFFLOAD_ENV, "auto")
    for free, expected in ((True, True), (False, False)):
        monkeypatch.setattr(placement, "_core_free", lambda free=free: free)
        assert placement.default_offload() is expected
    # 2 cores: idle but for this busy process -> 1 free; another busy process -> none; load that is
    # only this process's own start-up (own share above the load average) -> 1 free.
    assert placement.free_cores(2, 1.0, 1.0) == pytest.approx(1.0)
    assert placement.free_cores(2, 2.1, 1.0) == pytest.approx(-0.1)
    assert placement.free_cores(2, 0.2, 0.9) == pytest.approx(1.0)
    assert placement.free_cores(4, 1.5, 0.5) == pytest.approx(2.0)


def test_error_in_the_recorder_process_is_raised_in_the_caller_as_one_line(tmp_path, scenario, trace):
    path = tmp_path / "child_error.rrd"
    rec = FlightRecorder(path, recording_id="err", scenario=scenario, offload=True)
    rec.log_episode(0, trace)
    rec.log_outcome(0, "success", step="not a step", sim_time_s=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="invalid literal for int") as raised:
        rec.flush()
    assert "\n" not in str(raised.value)
    rec.log_episode(1, trace)  # the recorder goes on after the error
    rec.close()
    rec.close()  # idempotent
    assert has_footer(path) and not partial_path(path).exists()
    assert len(Recording(path).points("/map/aircraft/ep0001")[1]) == len(trace)
    # An error reported after the last call is raised by close(), after the file is finalised.
    with (
        pytest.raises(ValueError, match="invalid literal for int"),
        FlightRecorder(tmp_path / "late.rrd", recording_id="late", scenario=scenario, offload=True) as rec,
    ):
        rec.log_outcome(0, "success", step="x", sim_time_s=1.0)  # type: ignore[arg-type]
    assert has_footer(tmp_path / "late.rrd")


def test_closed_recorders_leave_no_child_processes(tmp_path, scenario, trace):
    recorders = [
        FlightRecorder(tmp_path / f"{i}.rrd", recording_id=f"r{i}", scenario=scenario, offload=True)
        for i in range(3)
    ]
    for rec in recorders:
        rec.log_episode(0, trace)
    for rec in recorders:
        rec.close()
        assert has_footer(rec.path) and not partial_path(rec.path).exists()  # complete on return
    children = [rec._writer.process for rec in recorders]
    for child in children:  # each exits on its own after its file is complete
        child.join(timeout=30)
    assert [child.exitcode for child in children] == [0, 0, 0]
    _reap()
    assert not _EXITING
    assert not [p for p in multiprocessing.active_children() if p.name.startswith("flightuq-recorder")]


@pytest.mark.parametrize("ref", [(0.0, 3.0), (10.0, 20.0), (-47.5, 170.0), (64.0, -20.0)])
def test_local_frame_is_geodesic_distance_and_azimuth(ref):
    """East/north = d (sin az, cos az) of the WGS84 geodesic from the reference, as PROJ's aeqd draws it."""
    rng = np.random.default_rng(7)
    lat = ref[0] + rng.uniform(-2.5, 2.5, 200)
    lon = ref[1] + rng.uniform(-2.5, 2.5, 200)
    local = LocalFrame(*ref).to_local(lat, lon)
    az, _, dist = GEOD.inv(np.full(200, ref[1]), np.full(200, ref[0]), lon, lat)
    np.testing.assert_allclose(np.hypot(local[:, 0], local[:, 1]), dist, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(np.degrees(np.arctan2(local[:, 0], local[:, 1])), az, atol=1e-9)
    aeqd = pyproj.Transformer.from_crs(
        "EPSG:4326",
        pyproj.CRS.from_proj4(f"+proj=aeqd +lat_0={ref[0]} +lon_0={ref[1]} +datum=WGS84 +units=m"),
        always_xy=True,
    )
    np.testing.assert_allclose(local, np.column_stack(aeqd.transform(lon, lat)), atol=1e-6)
    np.testing.assert_allclose(LocalFrame(*ref).to_geo(local[:, 0], local[:, 1]), np.c_[lat, lon], atol=1e-9)


def no_null_rows(path):
    """Every row of every chunk holds a value for each of its components (Rerun keeps null cells as rows)."""
    r = Recording(path)
    for chunk in r._chunks:
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            assert batch.column(name).null_count == 0, (chunk.entity_path, name)


def test_block_batches_read_back_as_the_trace_on_every_entity(tmp_path, scenario, trace):
    """Blocks of 7 decisions: each entity has exactly its rows (none empty), across block boundaries."""
    path = tmp_path / "blocks.rrd"
    with FlightRecorder(path, recording_id="blocks", scenario=scenario, map_track_every=10) as rec:
        with rec.episode(0, flush_every=7) as ep:
            for row in rows_of(trace):
                ep.add_step(**row)
            ep.finish("success")
        rec.log_episode(1, trace, label="one-go")
    no_null_rows(path)
    r = Recording(path)
    for key in ("ep0000", "one-go/ep0001"):
        for quantity in ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold", "p_d", "reward", "heading_deg"):
            steps, values = r.scalars(f"/series/{quantity}/{key}")
            np.testing.assert_array_equal(steps, trace.step)
            np.testing.assert_array_equal(values, getattr(trace, quantity), err_msg=f"{key} {quantity}")
        sim_t, _ = r.points(f"/local/enu/aircraft/{key}", "Points2D:positions", timeline="sim_time")
        np.testing.assert_array_equal(sim_t, np.trunc(trace.sim_time_s * 1e9) / 1e9)
        seg_steps, _ = r.rows(f"/local/enu/tracks/{key}", "LineStrips2D:strips")
        np.testing.assert_array_equal(seg_steps, trace.step[1:])
        state_steps, _ = r.rows(f"/controller/{key}", "StateChange:state")
        assert list(state_steps) == [0] + [e.step for e in trace.switch_events()]
        track_steps, tracks = r.strips(f"/map/tracks/{key}")
        assert list(track_steps) == [*range(10, len(trace), 10), len(trace) - 1]
        # Each row is the flight up to its step, one strip per controller run, joined where they change.
        for step, strips in zip(track_steps, tracks, strict=True):
            joined = np.vstack([strips[0]] + [s[1:] for s in strips[1:]])
            np.testing.assert_array_equal(joined, np.c_[trace.lat_deg, trace.lon_deg][: step + 1])
            runs = 1 + int(np.count_nonzero(trace.controller[1 : step + 1] != trace.controller[:step]))
            assert len(strips) == runs
    logs = r.text_logs("/events/ep0000")
    assert [e["step"] for e in logs if e["event"] == "switch"] == [e.step for e in trace.switch_events()]
    assert logs[-1]["outcome"] == "success" and logs[-1]["step"] == trace.step[-1]


def test_row_batch_refuses_columns_of_another_length():
    from flightuq.recording.transport import columns as fast

    batch = fast.RowBatch({"step": fast.sequence_index([0, 1, 2])})
    batch.add("/a", fast.scalars(np.zeros(3)))
    with pytest.raises(ValueError, match=r"RowBatch: /b:Scalars:scalars has 2 rows, the batch 3"):
        batch.add("/b", fast.scalars(np.zeros(2)))
    assert not fast.RowBatch(None)  # an empty batch sends nothing
    assert fast.RowBatch(None).chunks() == []


def test_any_values_are_typed_as_the_sdk_types_them():
    import pyarrow as pa

    from flightuq.recording.transport import columns as fast

    for values in (["a", "b"], [0.5, 1.0], [True], [3], [1, 2.5], ["x", None]):
        assert fast.any_values(values).type == pa.array(values).type, values


def test_column_builders_copy_numpy_memory_into_arrow_owned_buffers():
    """Sent arrays must not wrap numpy memory (Rerun's threads would take the GIL to free it): changing
    the numpy source after building leaves every built column as it was, values and types exact."""
    import pyarrow as pa

    from flightuq.recording.transport import columns

    lat_lon = np.array([[0.0, 3.0], [0.1, 2.9], [0.2, 2.8]])
    rgba = np.array([[1, 2, 3, 255], [4, 5, 6, 255], [7, 8, 9, 255]], dtype=np.uint8)
    values = np.array([0.5, 1.5, 2.5])
    steps = np.array([0, 1, 2])
    seconds = np.array([0.0, 1.0, 2.5])
    built = [
        *(c.values for c in columns.geo_points(lat_lon, rgba)),
        *(c.values for c in columns.scalars(values)),
        columns.sequence_index(steps),
        columns.duration_index(seconds),
    ]
    before = [a.to_pylist() for a in built]
    for source in (lat_lon, rgba, values, steps, seconds):
        source[...] = 0
    assert [a.to_pylist() for a in built] == before
    assert before[2] == [0.5, 1.5, 2.5] and before[3] == [0, 1, 2]
    assert built[3].type == pa.int64() and built[4].type == pa.duration("ns")
