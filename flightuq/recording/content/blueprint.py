"""Default layouts stored in every recording, so a file opens laid out (Rerun calls them blueprints)."""

from __future__ import annotations

import functools

import rerun as rr
import rerun.blueprint as rrb

from flightuq.recording.content import colors, paths

FLIGHT_TIMELINES = ("step", "sim_time")


def _history(timelines: tuple[str, ...]) -> list[rrb.VisibleTimeRange]:
    """Everything logged up to the time cursor, so per-step track segments draw the whole flight so far."""
    return [
        rrb.VisibleTimeRange(
            tl, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
        )
        for tl in timelines
    ]


def _whole_run_axis() -> rrb.TimeAxis:
    """Show every step on the time axis (the viewer's default is a window behind the time cursor)."""
    return rrb.TimeAxis(
        view_range=rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    )


def _series_view(name: str, *quantities: str) -> rrb.TimeSeriesView:
    """A view of some quantities; a one-quantity view colours its lines here, the recorder does it for
    views that mix quantities (see `paths.MIXED_VIEW_SERIES`)."""
    defaults = [] if len(quantities) > 1 else [rr.SeriesLines(colors=colors.SERIES_COLORS[quantities[0]])]
    return rrb.TimeSeriesView(
        name=name,
        origin=paths.SERIES,
        defaults=defaults,
        axis_x=_whole_run_axis(),
        contents=[f"+ {paths.SERIES}/{q}/**" for q in quantities],
    )


def _reward_terms_view() -> rrb.TimeSeriesView:
    """Each reward term of each episode as its own line (coloured and named by the drawing)."""
    return rrb.TimeSeriesView(
        name="Reward per term",
        origin=paths.SERIES,
        axis_x=_whole_run_axis(),
        contents=[f"+ {paths.REWARD_TERMS}/**"],
    )


def _scene_views() -> rrb.Container:
    """Map (needs tiles from the internet) next to the same scene in local metres (works offline)."""
    return rrb.Horizontal(
        rrb.MapView(name="Map", origin=paths.MAP, zoom=7.0),
        rrb.Tabs(
            rrb.Spatial2DView(
                name="Local (m, north up)", origin=paths.LOCAL, time_ranges=_history(FLIGHT_TIMELINES)
            ),
            rrb.Spatial2DView(name="Fields (north up)", origin=paths.FIELDS),
        ),
    )


# Built once per process (~1 ms each); a Blueprint is only read when a recorder stores it.
@functools.cache
def flight_blueprint(*, compare: bool = False) -> rrb.Blueprint:
    """Episodes: scene, controller state timeline and events on the left, time series on the right (the
    reward beside its terms).

    `compare` adds the divergence between backends.
    """
    series = [
        _series_view("Uncertainty (raw)", "u_e", "u_a", "threshold"),
        _series_view("Uncertainty (normalised)", "u_e_norm", "u_a_norm", "threshold"),
        rrb.Tabs(
            _series_view("Detection probability p_d", "p_d"),
            _series_view("Nearest detector (m)", "nearest_detector_m"),
        ),
        rrb.Horizontal(_series_view("Reward", "reward"), _reward_terms_view()),
        rrb.Tabs(
            _series_view("Heading (deg)", "heading_deg"),
            _series_view("Drift, track - heading (deg)", "drift_deg"),
            _series_view("Turbulence level (MIL-F-8785C)", "turbulence_level"),
            _series_view("Bank (deg)", "bank_deg"),
            _series_view("Action", "action"),
            _series_view("Altitude (m)", "altitude_m"),
            _series_view("Airspeed (m/s)", "airspeed_mps"),
        ),
    ]
    if compare:
        series.insert(
            0,
            rrb.TimeSeriesView(
                name="Divergence between backends (m)", origin=paths.DIVERGENCE, axis_x=_whole_run_axis()
            ),
        )
    left = rrb.Vertical(
        _scene_views(),
        rrb.StateTimelineView(name="Controller", origin=paths.CONTROLLER),
        rrb.TextLogView(name="Events", origin=paths.EVENTS),
        row_shares=[5, 1, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*series), column_shares=[3, 2]), collapse_panels=False
    )


@functools.cache
def training_blueprint() -> rrb.Blueprint:
    """Training: metric groups against `train_step`, field snapshots as images and on the map."""

    def group(name: str, group_name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=f"{paths.TRAIN}/{group_name}", axis_x=_whole_run_axis())

    metrics = rrb.Vertical(
        group("Batch uncertainty u_e, u_a, λ_e", "uncertainty"),
        group("Losses", "loss"),
        rrb.Horizontal(group("Entropy coefficient α", "alpha"), group("Success rate", "success")),
        rrb.Horizontal(group("Steps/s", "throughput"), group("Other", "other")),
    )
    fields = rrb.Vertical(
        rrb.Spatial2DView(name="Fields (north up)", origin=paths.FIELDS),
        rrb.MapView(name="Map", origin=paths.MAP, zoom=7.0),
        rrb.TextLogView(name="Events", origin=paths.EVENTS),
        row_shares=[3, 3, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(metrics, fields, column_shares=[3, 2]), collapse_panels=False)
