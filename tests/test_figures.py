"""Figures: the PNGs exist, are PNGs, and their pixels come from the data given."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from flightuq.episodes.episode import Episode
from flightuq.episodes.fields import UncertaintyField, heading_angles
from flightuq.figures import (
    divergence_figure,
    field_figure,
    field_grid_figure,
    plot_divergence,
    plot_field,
    plot_field_grid,
)
from flightuq.figures.heatmap import CMAP, DPI
from flightuq.figures.overlays import OTHER_COLOR, POLICY_COLOR, WIND_COLOR, turbulence_color
from flightuq.scenario import TurbulenceZone, Wind, load_scenario

SCENARIO = load_scenario("paper")
LAT, LON = np.linspace(-1.0, 1.0, 12), np.linspace(-0.5, 3.5, 20)
TOP = np.array(colormaps[CMAP](1.0)[:3])


def _field(peak_e=(2, 3), peak_a=(9, 16), scale=1.0) -> UncertaintyField:
    """Maps that are 0 except 1 (x scale) at one cell each."""
    u_e, u_a = np.zeros((12, 20)), np.zeros((12, 20))
    u_e[peak_e], u_a[peak_a] = scale, scale
    return UncertaintyField(LAT, LON, heading_angles(4), u_e, u_a)


def _pixels(path) -> np.ndarray:
    return imread(path)[..., :3]


def _near(pixels: np.ndarray, rgb, tol: float = 0.04) -> np.ndarray:
    return np.all(np.abs(pixels - np.asarray(rgb)) < tol, axis=-1)


def _pixel_of(fig, ax, lon: float, lat: float) -> tuple[int, int]:
    """(row, col) in the saved PNG of a data point on `ax`."""
    fig.canvas.draw()
    x, y = ax.transData.transform((lon, lat))
    return round(float(fig.bbox.height - y)), round(float(x))


def _inside_axes(pixels: np.ndarray, fig, ax) -> np.ndarray:
    """Mask of the saved PNG's pixels inside `ax` (its frame left out)."""
    fig.canvas.draw()  # the constrained layout places the axes when drawn
    (x0, y0), (x1, y1) = ax.get_window_extent().get_points()
    h = fig.bbox.height
    inside = np.zeros(pixels.shape[:2], bool)
    inside[int(h - y1) + 2 : int(h - y0) - 2, int(x0) + 2 : int(x1) - 2] = True
    return inside


def _brightest_cells(path, fig, ax) -> np.ndarray:
    """Pixels inside the heatmap axes with the colour map's top colour."""
    pixels = _pixels(path)
    return np.argwhere(_near(pixels, TOP) & _inside_axes(pixels, fig, ax))


def test_plot_field_writes_a_png_atomically(tmp_path):
    out = plot_field(_field(), SCENARIO, channel="epistemic", out=tmp_path / "f.png", title="t")
    assert out == tmp_path / "f.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 2000
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]  # no temp file left


@pytest.mark.parametrize(("channel", "peak"), [("epistemic", (2, 3)), ("aleatoric", (9, 16))])
def test_the_brightest_colour_sits_on_the_cell_of_the_maximum(tmp_path, channel, peak):
    field = _field()
    out = plot_field(field, SCENARIO, channel=channel, out=tmp_path / "f.png")
    fig = field_figure(field, SCENARIO, channel=channel)
    assert fig.dpi == DPI
    ax = fig.axes[0]
    bright = _brightest_cells(out, fig, ax)
    assert len(bright) > 4
    row, col = _pixel_of(fig, ax, LON[peak[1]], LAT[peak[0]])
    cell_w = abs(_pixel_of(fig, ax, LON[1], LAT[0])[1] - _pixel_of(fig, ax, LON[0], LAT[0])[1])
    assert np.abs(bright.mean(axis=0) - (row, col)).max() < cell_w / 2
    assert np.abs(bright - (row, col)).max() <= cell_w  # nowhere else
    north, south = _pixel_of(fig, ax, LON[0], LAT[-1]), _pixel_of(fig, ax, LON[-1], LAT[0])
    assert north[0] < south[0] and north[1] < south[1]  # north up, west left


def test_different_fields_give_different_images(tmp_path):
    a = plot_field(_field(peak_e=(2, 3)), SCENARIO, channel="epistemic", out=tmp_path / "a.png")
    b = plot_field(_field(peak_e=(8, 12)), SCENARIO, channel="epistemic", out=tmp_path / "b.png")
    same = plot_field(_field(peak_e=(2, 3)), SCENARIO, channel="epistemic", out=tmp_path / "c.png")
    assert not np.array_equal(_pixels(a), _pixels(b))
    np.testing.assert_array_equal(_pixels(a), _pixels(same))


def test_both_raw_is_two_panels_and_both_normalised_is_their_maximum():
    field = _field()
    raw = field_figure(field, SCENARIO, channel="both")
    assert len([ax for ax in raw.axes if ax.collections and ax.get_xlabel()]) == 2
    scored = field_figure(field, SCENARIO, channel="both", scale="minmax")
    heat = [ax for ax in scored.axes if ax.get_xlabel()]
    assert len(heat) == 1
    mesh = next(c for c in heat[0].collections if c.get_array() is not None)
    np.testing.assert_array_equal(
        np.asarray(mesh.get_array()).reshape(12, 20), np.maximum(field.u_e, field.u_a)
    )
    assert "minmax" in scored.axes[-1].get_ylabel()


def test_a_long_title_is_wrapped_inside_the_figure():
    """The reproduction's Figure 2 caption (two lines, the first ~85 characters) ran off both edges of a
    single map: each line now wraps to the figure's width and the title's box lies inside it."""
    title = (
        "Figure 2: Agent-3 seed 0 (of n = 3 seeds), aleatoric field at step 200,001 (min-max)\n"
        "n = 5 monitored flights: policy green, heuristic purple"
    )
    fig = field_figure(_field(), SCENARIO, channel="aleatoric", scale="minmax", title=title)
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig.bbox.x1 and box.y1 <= fig.bbox.y1
    shown = fig._suptitle.get_text()
    assert shown.replace("\n", " ") == title.replace("\n", " ") and shown.count("\n") >= 2


def test_tracks_are_coloured_by_controller(tmp_path):
    n = 30
    episode = Episode(
        step=np.arange(n),
        sim_time_s=np.arange(n) * 20.0,
        lat_deg=np.linspace(0.5, -0.5, n),
        lon_deg=np.linspace(3.0, -0.2, n),
        heading_deg=np.zeros(n),
        altitude_m=np.zeros(n),
        airspeed_mps=np.zeros(n),
        p_d=np.zeros(n),
        reward=np.zeros(n),
        controller=["policy"] * 10 + ["descend-uncertainty"] * 10 + ["policy"] * 10,
    )
    plain = _pixels(plot_field(_field(), SCENARIO, channel="epistemic", out=tmp_path / "a.png"))
    flown = _pixels(
        plot_field(_field(), SCENARIO, channel="epistemic", out=tmp_path / "b.png", episodes=[episode])
    )
    for color in (POLICY_COLOR, OTHER_COLOR):
        assert _near(flown, to_rgb(color), 0.02).sum() > 50 > _near(plain, to_rgb(color), 0.02).sum()


def test_grid_shares_one_colour_scale(tmp_path):
    small, large = _field(scale=1.0), _field(scale=10.0)
    for shared in (True, False):
        out = plot_field_grid([small, large], ["1x", "10x"], tmp_path / f"{shared}.png", shared_scale=shared)
        fig = field_grid_figure([small, large], ["1x", "10x"], shared_scale=shared)
        heat = [ax for ax in fig.axes if ax.get_title()]
        bright = [len(_brightest_cells(out, fig, ax)) for ax in heat]
        assert bright[1] > 4
        assert (bright[0] == 0) if shared else (bright[0] > 4)


def test_grid_takes_rows_and_checks_titles(tmp_path):
    f = _field()
    fig = field_grid_figure([[f, f, f], [f, f]], [["a", "b", "c"], ["d", "e"]], scenario=SCENARIO)
    assert sorted(ax.get_title() for ax in fig.axes if ax.get_visible() and ax.get_title()) == list("abcde")
    with pytest.raises(ValueError, match="titles"):
        plot_field_grid([f, f], ["only one"], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


WEATHER = dataclasses.replace(
    SCENARIO,
    wind=Wind((15.0, 15.0), (270.0, 270.0)),
    turbulence_zones=(TurbulenceZone(0.4, 1.5, 30_000.0, 6),),
)


def test_weather_zones_and_wind_arrow_are_drawn_with_their_legend(tmp_path):
    out = plot_field(_field(), WEATHER, channel="epistemic", out=tmp_path / "w.png")
    fig = field_figure(_field(), WEATHER, channel="epistemic")
    ax = fig.axes[0]
    pixels = _pixels(out)
    inside = _inside_axes(pixels, fig, ax)
    plain = _pixels(plot_field(_field(), SCENARIO, channel="epistemic", out=tmp_path / "p.png"))

    # The severe zone's ring: its pixels centre on the zone and lie at its radius (30 km = 0.2695 deg of
    # longitude at lat 0.4 to within 0.3 %).
    zone = _near(pixels, to_rgb(turbulence_color(6)), 0.03) & inside
    assert zone.sum() > 100 and (_near(plain, to_rgb(turbulence_color(6)), 0.03) & inside).sum() == 0
    rows, cols = np.nonzero(zone)
    centre = _pixel_of(fig, ax, 1.5, 0.4)
    east = _pixel_of(fig, ax, 1.5 + 30_000.0 / (111_319.49 * np.cos(np.radians(0.4))), 0.4)
    assert np.abs(np.array([rows.mean(), cols.mean()]) - centre).max() < 3
    radius_px = east[1] - centre[1]
    assert np.abs(np.hypot(rows - centre[0], cols - centre[1]) - radius_px).max() < 3

    # The wind: an arrow from the start (0, 3) east to where 15 m/s carries the air in an hour (54 km).
    arrow = _near(pixels, to_rgb(WIND_COLOR), 0.03) & inside
    assert arrow.sum() > 50 and (_near(plain, to_rgb(WIND_COLOR), 0.03) & inside).sum() == 0
    start = np.array(_pixel_of(fig, ax, 3.0, 0.0))
    tip = np.array(_pixel_of(fig, ax, 3.0 + 54_000.0 / 111_319.49, 0.0))
    rows, cols = np.nonzero(arrow)
    assert np.abs(rows - start[0]).max() < 8  # along the parallel: a head a few pixels wide
    assert tip[1] - start[1] > 40  # the arrow is long enough for the checks to tell its length
    # The head's point is antialiased: its last pixels are not quite the arrow's colour.
    assert cols.min() >= start[1] - 3 and abs(cols.max() - tip[1]) <= 4

    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "severe turbulence" in labels and "wind 15 m/s from 270° (1 h of drift)" in labels
    still = [
        t.get_text() for t in field_figure(_field(), SCENARIO, channel="epistemic").legends[0].get_texts()
    ]
    assert not [t for t in still if "wind" in t or "turbulence" in t]


def test_divergence_figure_draws_each_case_median_and_quartiles(tmp_path):
    cases = {"open_loop": "weather, open loop", "still_air_open_loop": "still air, open loop"}
    report = {"scenario": "s", "weather": "wind 15 m/s from 270°", "controller": "baseline", "episodes": 3}
    report["cases"] = cases
    for k, name in enumerate(cases):
        median = (10.0 ** (k + 1)) * np.arange(6.0)
        report[name] = {
            "position_divergence_m": {
                "median": list(median),
                "p25": list(0.5 * median),
                "p75": list(2 * median),
            }
        }
    out = plot_divergence(report, tmp_path / "divergence.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ax = divergence_figure(report).axes[0]
    lines = ax.get_lines()
    assert [line.get_label() for line in lines] == list(cases.values())
    for line, name in zip(lines, cases, strict=True):
        np.testing.assert_array_equal(line.get_xdata(), np.arange(1, 6))  # the start (0 m) is left out
        np.testing.assert_array_equal(line.get_ydata(), report[name]["position_divergence_m"]["median"][1:])
    bands = ax.collections
    assert len(bands) == 2
    band = bands[1].get_paths()[0].vertices  # the still-air case's 25-75 % band
    assert band[:, 1].min() == pytest.approx(50.0) and band[:, 1].max() == pytest.approx(1000.0)
    assert ax.get_yscale() == "log"
