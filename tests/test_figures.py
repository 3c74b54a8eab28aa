"""Figures: the PNGs exist, are PNGs, and their pixels come from the data given."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from flightuq.episodes.episode import Episode
from flightuq.episodes.fields import UncertaintyField, heading_angles
from flightuq.figures import field_figure, field_grid_figure, plot_field, plot_field_grid
from flightuq.figures.heatmap import CMAP, DPI
from flightuq.figures.overlays import OTHER_COLOR, POLICY_COLOR
from flightuq.scenario import load_scenario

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


def _brightest_cells(path, fig, ax) -> np.ndarray:
    """Pixels inside the heatmap axes with the colour map's top colour."""
    pixels = _pixels(path)
    (x0, y0), (x1, y1) = ax.get_window_extent().get_points()
    h = fig.bbox.height
    inside = np.zeros(pixels.shape[:2], bool)
    inside[int(h - y1) + 2 : int(h - y0) - 2, int(x0) + 2 : int(x1) - 2] = True
    return np.argwhere(_near(pixels, TOP) & inside)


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
