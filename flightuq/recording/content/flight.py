"""Flown episodes as drawings: positions, tracks, the episode's wind as an arrow from its start, time series
(reward terms, drift and turbulence level included), the controller lane and events, for a whole episode
or block by block as it is flown."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pyarrow as pa
import rerun as rr

from flightuq.episodes.episode import Episode
from flightuq.episodes.wind import ARROW_S, arrow_tip, episode_wind_label
from flightuq.recording.content import colors, paths, track
from flightuq.recording.content.canvas import Canvas, EpisodeState, decision_index
from flightuq.recording.content.events import LogEvent, event_batches
from flightuq.recording.content.geometry import geodesic_arrow
from flightuq.recording.transport import columns as fast


@functools.cache
def _style_colors(color: colors.RGBA) -> fast.Column:
    return fast.Column(
        rr.SeriesLines.descriptor_colors(), fast.owned(fast.pack_colors(np.array(color))), np.array([1])
    )


def _series_style(color: colors.RGBA, name: str) -> list[fast.Column]:
    """`rr.SeriesLines(colors=color, names=name)` as one static row."""
    names = fast.Column(rr.SeriesLines.descriptor_names(), pa.array([name], pa.string()), np.array([1]))
    return [_style_colors(color), names]


@functools.cache
def _lane_config(names: tuple[str, ...]) -> tuple[fast.Column, ...]:
    """`rr.StateConfiguration(values=names, colors=<controller colours>)` as one static row."""
    lane = rr.StateConfiguration(values=list(names), colors=[colors.controller_color(n) for n in names])
    return tuple(fast.as_row(lane))


def _fill(color: colors.RGBA, n: int) -> np.ndarray:
    return np.tile(np.array(color, dtype=np.uint8), (n, 1))


def _subset(index: dict[str, pa.Array], rows: np.ndarray | slice) -> fast.RowBatch:
    """A batch on some rows of `index` (a slice, or the positions where a mask is set)."""
    if isinstance(rows, slice):
        return fast.RowBatch({name: values[rows] for name, values in index.items()})
    take = pa.array(np.flatnonzero(rows))
    return fast.RowBatch({name: values.take(take) for name, values in index.items()})


@dataclass(frozen=True)
class EpisodeBlock:
    """Consecutive states of episode `key` (`first`: its first block; `final`: its last) and the episode's
    `events` that happened in them, drawn into one send. `color` replaces the controller colours."""

    key: str
    episode: Episode
    color: colors.RGBA | None = None
    first: bool = True
    final: bool = True
    events: tuple[LogEvent, ...] = ()

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        if len(self.episode) == 0:
            return []
        if self.first:
            canvas.episodes[self.key] = EpisodeState()
        state = canvas.episodes.pop(self.key) if self.final else canvas.episodes[self.key]
        return self._batches(canvas, state)

    def _batches(self, canvas: Canvas, state: EpisodeState) -> list[fast.RowBatch]:
        """`state` holds the episode's earlier positions and controllers; this block is added to it."""
        ep, key = self.episode, self.key
        n = len(ep)
        index = decision_index(ep.step, ep.sim_time_s)
        lat_lon = np.column_stack([ep.lat_deg, ep.lon_deg])
        local = canvas.local(ep.lat_deg, ep.lon_deg)
        point_colors = (
            _fill(self.color, n) if self.color is not None else colors.controller_colors(ep.controller)
        )
        static = fast.RowBatch(None)
        # Every entity with a value at each decision of the block goes into one batch.
        rows = fast.RowBatch(index)
        rows.add(paths.on_map("aircraft", key), fast.geo_points(lat_lon, point_colors))
        rows.add(paths.on_local("aircraft", key), fast.points2d(local, point_colors))
        self._series(state, rows, static)
        if self.first:
            self._wind(canvas, static)

        # Track segment i joins decision i-1 to i and is coloured by who flew it (the controller at i-1).
        # The first block has no segment at its first decision: those n-1 rows are a batch of their own.
        joined = track.segments(state, local, point_colors)
        segment_rows = rows if state.size else _subset(index, slice(1, None))
        if joined is not None:
            segment_rows.add(paths.on_local("tracks", key), fast.segments2d(*joined))

        lane = self._lane(state, static, index)
        # The map view shows only the latest row of an entity, so the track there is the whole flight
        # so far, re-drawn every `map_track_every` decisions (a few dozen rows per episode).
        start = state.size
        state.extend(lat_lon, ep.controller, point_colors, local[-1])
        pick, ends = track.map_track_rows(start, n, canvas.map_track_every, final=self.final)
        tracks = None
        if len(ends):
            tracks = _subset(index, pick).add(
                paths.on_map("tracks", key), track.map_track_columns(state, ends)
            )
        batches = [static, rows, segment_rows if segment_rows is not rows else None, lane, tracks]
        return [b for b in batches if b is not None] + event_batches(key, self.events)

    def _series(self, state: EpisodeState, rows: fast.RowBatch, static: fast.RowBatch) -> None:
        """The time series and reward terms; lines sharing a view get their colour and name once."""
        ep, key = self.episode, self.key
        for quantity in paths.FLIGHT_SERIES:
            values = getattr(ep, quantity)
            if values is not None:
                if self.first and quantity in paths.MIXED_VIEW_SERIES:
                    style = _series_style(colors.SERIES_COLORS[quantity], f"{quantity} {key}")
                    static.add(paths.series(quantity, key), style)
                rows.add(paths.series(quantity, key), fast.scalars(values))
        for term, values in ep.reward_terms.items():
            if term not in state.styled_terms:
                style = _series_style(colors.reward_term_color(term), f"{term} {key}")
                static.add(paths.reward_term(term, key), style)
            rows.add(paths.reward_term(term, key), fast.scalars(values))
        state.styled_terms = state.styled_terms.union(ep.reward_terms)

    def _wind(self, canvas: Canvas, static: fast.RowBatch) -> None:
        """The episode's wind (each episode has its own where it is randomised) as an arrow from its start
        to where the wind alone carries the air in `ARROW_S`, labelled with speed and direction; none in
        still air."""
        ep = self.episode
        north, east = ep.wind_mps
        if np.hypot(north, east) < 0.05:  # calm
            return
        start = float(ep.lat_deg[0]), float(ep.lon_deg[0])
        tip = arrow_tip(*start, north, east)
        label = f"{episode_wind_label(north, east)} (arrow: {ARROW_S / 3600:g} h of drift)"
        local = canvas.local(np.array([start[0], tip[0]]), np.array([start[1], tip[1]]))
        arrow = rr.Arrows2D(
            origins=local[:1], vectors=local[1:] - local[:1], labels=[label], colors=colors.WIND_COLOR
        )
        static.add(paths.on_local("wind", self.key), fast.as_row(arrow))
        strips = rr.GeoLineStrings(
            lat_lon=geodesic_arrow(*start, *tip), colors=colors.WIND_COLOR, radii=rr.Radius.ui_points(2.0)
        )
        static.add(paths.on_map("wind", self.key), fast.as_row(strips))

    def _lane(
        self, state: EpisodeState, static: fast.RowBatch, index: dict[str, pa.Array]
    ) -> fast.RowBatch | None:
        """Controller state: one row where the controller changes (and at the episode's first decision);
        the lane's colours are re-sent when a new controller name appears."""
        names = self.episode.controller
        changed = np.r_[not state.size or names[0] != state.controller[-1], names[1:] != names[:-1]]
        if not changed.any():
            return None
        seen = state.lane | set(names[changed].tolist())
        if seen != state.lane:
            state.lane = frozenset(seen)
            static.add(paths.controller(self.key), _lane_config(tuple(sorted(seen))))
        lane = _subset(index, changed)
        return lane.add(
            paths.controller(self.key), fast.text(rr.StateChange.descriptor_state(), names[changed])
        )


@dataclass(frozen=True)
class WholeEpisode:
    """A finished episode in one go: its states, switch events, failure and outcome."""

    key: str
    episode: Episode
    color: colors.RGBA | None = None

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        ep = self.episode
        events = [LogEvent.switch(e) for e in ep.switch_events()]
        if len(ep):
            last = int(ep.step[-1]), float(ep.sim_time_s[-1])
            if ep.failure:
                events.append(LogEvent.note(f"failure: {ep.failure}", *last, level="ERROR"))
            if ep.outcome is not None:
                events.append(LogEvent.outcome(ep.outcome, *last))
            return EpisodeBlock(self.key, ep, self.color, events=tuple(events)).draw(canvas)
        return event_batches(self.key, events)


@dataclass(frozen=True)
class FinalTrack:
    """The whole-flight map track of an episode whose states were all drawn already, at its last one."""

    key: str
    step: int
    sim_time_s: float

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        state = canvas.episodes.pop(self.key)
        batch = fast.RowBatch(decision_index([self.step], [self.sim_time_s]))
        return [
            batch.add(
                paths.on_map("tracks", self.key), track.map_track_columns(state, np.array([state.size]))
            )
        ]


@dataclass(frozen=True)
class Series:
    """One scalar per decision on `entity` (e.g. the divergence between two backends' tracks)."""

    entity: str
    step: np.ndarray
    sim_time_s: np.ndarray
    values: np.ndarray

    def draw(self, canvas: Canvas) -> list[fast.RowBatch]:
        batch = fast.RowBatch(decision_index(self.step, self.sim_time_s))
        return [batch.add(self.entity, fast.scalars(self.values))]
