"""Render modes of the single envs: "rgb_array" frames (both backends), the "rerun" stream, their options."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from support.readback import Recording

import flightuq  # noqa: F401 (registers the ids)
from flightuq import geodesy
from flightuq.envs.heading_env import HeadingKinematicEnv
from flightuq.envs.render import COLORS
from flightuq.errors import ConfigError
from flightuq.registration import JSBSIM_ID, KINEMATIC_ID
from flightuq.scenario import load_scenario

PAPER = load_scenario("paper")
DETECTOR = PAPER.detectors[0]
BACKENDS = [KINEMATIC_ID, JSBSIM_ID]
WEST = {"lat_deg": 0.0, "lon_deg": 3.0, "heading_deg": -90.0}  # due west from the paper's start


@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("FLIGHTUQ_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def frame_env(env_id: str, **options) -> gym.Env:
    return gym.make(env_id, scenario=PAPER, render_mode="rgb_array", render_options=options or None)


def pixel(bounds, lat: float, lon: float) -> tuple[int, int]:
    """(row, column) of the pixel a position falls in: the frame spans the bounds, north up."""
    col = (lon - bounds.west_deg) / (bounds.east_deg - bounds.west_deg) * bounds.width
    row = (bounds.north_deg - lat) / (bounds.north_deg - bounds.south_deg) * bounds.height
    return math.floor(row), math.floor(col)


def centres(bounds, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) of pixel centres."""
    lat = bounds.north_deg - (rows + 0.5) * (bounds.north_deg - bounds.south_deg) / bounds.height
    lon = bounds.west_deg + (cols + 0.5) * (bounds.east_deg - bounds.west_deg) / bounds.width
    return lat, lon


def coloured(frame: np.ndarray, name: str) -> np.ndarray:
    return np.all(frame == COLORS[name], axis=-1)


def near(mask: np.ndarray, row: float, col: float, radius: int = 1) -> bool:
    """Any pixel of the mask within `radius` pixels (a square) of (row, col)."""
    r, c = math.floor(row), math.floor(col)
    return bool(mask[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1].any())


def test_the_view_spans_the_scene_with_a_margin_and_square_pixels():
    bounds = HeadingKinematicEnv(render_mode="rgb_array", render_options={"width": 320, "height": 240})
    b = bounds._view.bounds
    mid = math.radians(0.5 * (b.north_deg + b.south_deg))
    # A pixel is as many metres wide (along the middle parallel) as it is tall.
    assert (b.east_deg - b.west_deg) * math.cos(mid) / b.width == pytest.approx(
        (b.north_deg - b.south_deg) / b.height, rel=1e-12
    )
    extent = 3.0  # goal (lon 0) to start (lon 3): the scene's larger extent
    assert b.west_deg == pytest.approx(0.0 - 0.1 * extent, rel=1e-9)
    assert b.east_deg == pytest.approx(3.0 + 0.1 * extent, rel=1e-9)
    assert b.south_deg == pytest.approx(-b.north_deg, abs=1e-9)  # the scene is symmetric about lat 0


@pytest.mark.parametrize("env_id", BACKENDS)
def test_reset_frame_draws_rings_detector_goal_start_and_aircraft_where_they_are(env_id):
    env = frame_env(env_id, width=320, height=240)
    _, info = env.reset(seed=0, options=WEST)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    b = env.unwrapped._view.bounds
    metres_per_px = (b.north_deg - b.south_deg) / b.height * 110_574.0  # a degree of latitude at the equator

    # Every ring pixel's centre lies within 0.75 px of its ring (at most ~0.71 px off a line through the
    # pixel), and the ring is closed (an 8-connected circle of radius r has ~5.7 r pixels).
    for k, name in ((1.0, "ring_1x"), (2.0, "ring_2x")):
        rows, cols = np.nonzero(coloured(frame, name))
        distance, _ = geodesy.inverse(
            *centres(b, rows, cols), np.full(len(rows), 0.0), np.full(len(rows), 1.5)
        )
        radius_px = k * DETECTOR.range_m / metres_per_px
        assert np.abs(distance - k * DETECTOR.range_m).max() <= 0.75 * metres_per_px, name
        assert len(rows) >= 5.0 * radius_px, name
    assert coloured(frame, "detector")[pixel(b, DETECTOR.lat_deg, DETECTOR.lon_deg)]

    # The goal meridian (lon 0), two pixels wide: the column it falls in and the next, every row.
    _, goal_col = pixel(b, 0.0, 0.0)
    goal = coloured(frame, "goal")
    assert goal[:, goal_col].all() and goal[:, goal_col + 1].all() and not goal[:, goal_col - 1].any()
    assert goal.sum() == 2 * b.height

    # The start marker (5 x 5 px) around lon 3, partly under the aircraft, which points west.
    start_row, start_col = pixel(b, 0.0, 3.0)
    rows, cols = np.nonzero(coloured(frame, "start"))
    assert len(rows) > 0 and np.abs(rows - start_row).max() <= 2 and np.abs(cols - start_col).max() <= 2
    aircraft = coloured(frame, "aircraft")
    assert aircraft[pixel(b, info["lat_deg"], info["lon_deg"])]
    length = env.unwrapped._view.marker_px
    h = math.radians(info["heading_deg"])
    ahead = np.array([-math.cos(h), math.sin(h)])  # (row, col) per pixel along the heading
    assert near(aircraft, *(np.array([start_row + 0.5, start_col + 0.5]) + 1.2 * length * ahead))
    assert not near(aircraft, *(np.array([start_row + 0.5, start_col + 0.5]) - 1.2 * length * ahead))


@pytest.mark.parametrize("env_id", BACKENDS)
def test_frames_follow_the_aircraft_and_keep_its_track(env_id):
    """Flying straight west: each frame differs from the last only around the aircraft; the aircraft is at
    each position; the positions it left behind are drawn as track."""
    env = frame_env(env_id)
    _, info = env.reset(seed=0, options=WEST)
    b = env.unwrapped._view.bounds
    length = env.unwrapped._view.marker_px
    frames, positions = [env.render()], [(info["lat_deg"], info["lon_deg"])]
    steps = 25
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        assert not (terminated or truncated)
        frames.append(env.render())
        positions.append((info["lat_deg"], info["lon_deg"]))
    for k in range(1, steps + 1):
        assert coloured(frames[k], "aircraft")[pixel(b, *positions[k])]
        changed_rows, changed_cols = np.nonzero(np.any(frames[k] != frames[k - 1], axis=-1))
        assert len(changed_rows) > 0
        # Every changed pixel is within the marker's reach of the old or the new position.
        reach = np.full(len(changed_rows), np.inf)
        for lat, lon in positions[k - 1 : k + 1]:
            row, col = pixel(b, lat, lon)
            reach = np.minimum(reach, np.hypot(changed_rows - row, changed_cols - col))
        assert reach.max() <= 1.6 * length
    track = coloured(frames[-1], "track")
    end = pixel(b, *positions[-1])
    behind = [p for p in positions if 0.8 * length < math.dist(pixel(b, *p), end) and p[1] < 2.99]
    assert len(behind) >= 5
    assert all(near(track, *pixel(b, *p), radius=0) for p in behind)


def test_an_aircraft_outside_the_view_is_drawn_on_its_edge():
    env = frame_env(KINEMATIC_ID)
    env.reset(seed=0, options={"lat_deg": 5.0, "lon_deg": 1.5, "heading_deg": 0.0})  # north of the view
    assert env.unwrapped._view.bounds.north_deg < 5.0
    rows, cols = np.nonzero(coloured(env.render(), "aircraft"))
    _, det_col = pixel(env.unwrapped._view.bounds, 0.0, 1.5)
    assert len(rows) > 0 and rows.min() == 0 and rows.max() < env.unwrapped._view.marker_px
    assert abs(np.median(cols) - det_col) <= 1


def test_rgb_array_list_collects_a_frame_per_state():
    env = gym.make(KINEMATIC_ID, render_mode="rgb_array_list")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(1, np.float32))
    frames = env.render()
    assert len(frames) == 4 and all(f.shape == (400, 400, 3) for f in frames)


@pytest.mark.parametrize("env_id", BACKENDS)
def test_check_env_passes_with_the_render_modes(env_id, tmp_path):
    """check_env re-makes the env in every declared mode; the rerun one writes to tmp_path (first step on)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id, render_mode="rgb_array", render_options={"path": tmp_path / "check.rrd"})
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert env.metadata["render_modes"] == ["rgb_array", "rerun"] and env.metadata["render_fps"] > 0


@pytest.mark.parametrize(
    ("mode", "options", "message"),
    [
        ("video", None, r"render_mode 'video': unknown; allowed: None, 'rgb_array', 'rerun'$"),
        ("rgb_array", {"colour": 1}, r"render_options \['colour'\]: unknown; allowed: width, height, path, "),
        (
            "rgb_array",
            {"width": 8},
            r"render_options\['width'\]: 8; allowed: a whole number of pixels from 16",
        ),
        ("rgb_array", {"height": 200.0}, r"render_options\['height'\]: 200.0; allowed: a whole number"),
        ("rgb_array", {"width": True}, r"render_options\['width'\]: True; allowed: a whole number"),
        ("rerun", {"spawn": "yes"}, r"render_options\['spawn'\]: 'yes'; allowed: True, False or None$"),
        (
            "rerun",
            {"connect": "http://x"},
            r"render_options\['connect'\]: 'http://x' is not a Rerun viewer URL",
        ),
    ],
)
def test_bad_render_modes_and_options_are_one_clear_config_error(mode, options, message):
    with pytest.raises(ConfigError, match=message):
        HeadingKinematicEnv(render_mode=mode, render_options=options)


def test_frames_do_not_import_rerun():
    code = (
        "import sys, numpy as np, gymnasium as gym, flightuq\n"
        "env = gym.make('flightuq/HeadingKinematic-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0); env.step(np.zeros(1, np.float32)); env.render(); env.close()\n"
        "assert 'rerun' not in sys.modules, 'rerun imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_rerun_mode_streams_one_point_per_state_and_each_episode(tmp_path):
    """Episode 0 flies to the goal (outcome logged), episode 1 is cut short by close(): each state is one
    map point on the step timeline, at the position and with the reward the env reported."""
    path = tmp_path / "live.rrd"
    env = gym.make(
        KINEMATIC_ID,
        render_mode="rerun",
        render_options={"path": path, "recording_id": "env-live", "controller": "baseline"},
    )
    flown = []
    for seed, start, limit in (
        (1, {"lat_deg": 0.3, "lon_deg": 0.05, "heading_deg": -90.0}, 100),
        (2, None, 4),
    ):
        _, info = env.reset(seed=seed, options=start)
        infos, rewards = [info], [0.0]
        for _ in range(limit):
            _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
            infos.append(info)
            rewards.append(reward)
            if terminated or truncated:
                break
        flown.append((infos, rewards))
    assert not path.exists()  # written to its .partial.rrd until complete
    env.close()
    assert flown[0][0][-1]["outcome"] == "success" and len(flown[0][0]) == 7  # 6 decisions of ~1 km
    r = Recording(path)
    assert r.recording_id == "env-live"
    for k, (infos, rewards) in enumerate(flown):
        steps, points = r.points(f"/map/aircraft/ep{k:04d}")
        np.testing.assert_array_equal(steps, np.arange(len(infos)))
        np.testing.assert_array_equal(np.vstack(points), [[i["lat_deg"], i["lon_deg"]] for i in infos])
        _, reward = r.scalars(f"/series/reward/ep{k:04d}")
        np.testing.assert_array_equal(reward, rewards)
    outcomes = [row for row in r.text_logs("/events/ep0000") if row.get("event") == "outcome"]
    assert [(row["outcome"], row["step"]) for row in outcomes] == [("success", 6)]
    assert not [row for row in r.text_logs("/events/ep0001") if row.get("event") == "outcome"]


def test_rerun_mode_opens_nothing_until_the_first_step(tmp_path):
    env = HeadingKinematicEnv(render_mode="rerun", render_options={"path": tmp_path / "x.rrd"})
    env.reset(seed=0)
    assert env.render() is None
    env.close()
    env.close()  # twice is fine
    assert list(tmp_path.iterdir()) == []


def test_rerun_mode_records_the_weather_flown(tmp_path):
    """In a steady wind the live stream carries the drift per state and the episode's wind arrow."""
    path = tmp_path / "windy.rrd"
    env = gym.make(KINEMATIC_ID, scenario="paper-wind", render_mode="rerun", render_options={"path": path})
    _, info = env.reset(seed=0)
    drifts = [info["drift_deg"]]
    for _ in range(5):
        *_, info = env.step(np.zeros(1, np.float32))
        drifts.append(info["drift_deg"])
    env.close()
    r = Recording(path)
    _, recorded = r.scalars("/series/drift_deg/ep0000")
    np.testing.assert_allclose(recorded, drifts)
    assert abs(drifts[-1]) > 1.0  # a 15 m/s wind off the nose-right quarter: the track is not the heading
    assert "/map/wind/ep0000" in r.entities("/map")
