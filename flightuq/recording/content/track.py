"""An episode's track drawn as lines: per-decision segments in local metres, and the whole flight so far
on the map, one strip per run of the same controller."""

from __future__ import annotations

import numpy as np
import rerun as rr

from flightuq.recording.content.canvas import EpisodeState
from flightuq.recording.transport import columns as fast


def segments(
    state: EpisodeState, local: np.ndarray, colors: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """(m, 2, 2) segments joining consecutive decisions, from the last one drawn before this block on, and
    their colours (who flew each: the controller at its start); None when there is nothing to join."""
    if state.size:
        local = np.r_[state.last_local[None, :], local]
        colors = np.r_[state.colors[-1:], colors]
    if len(local) < 2:
        return None
    return np.stack([local[:-1], local[1:]], axis=1), colors[:-1]


def map_track_columns(state: EpisodeState, ends: np.ndarray) -> list[fast.Column]:
    """One map-track row per entry of `ends`: the first `end` positions, one strip per controller run.

    Strips share their joining point, so the line is unbroken where the controller changes. All rows'
    strips are gathered from the state with one index array.
    """
    names = state.controller
    run_starts = np.r_[0, np.flatnonzero(names[1:] != names[:-1]) + 1]
    # Row r holds the runs that start before its end; strip j runs to the next run's start (inclusive).
    per_row = np.searchsorted(run_starts, ends, side="left")
    row_of_strip = np.repeat(np.arange(len(ends)), per_row)
    strip_in_row = np.arange(len(row_of_strip)) - np.repeat(np.cumsum(per_row) - per_row, per_row)
    a = run_starts[strip_in_row]
    nxt = np.r_[run_starts[1:], len(names)][strip_in_row] + 1
    b = np.minimum(nxt, ends[row_of_strip])
    lengths = b - a
    gather = np.repeat(a - (np.cumsum(lengths) - lengths), lengths) + np.arange(lengths.sum())
    return fast.geo_line_strings_flat(
        state.lat_lon[gather], lengths, state.colors[a], rr.Radius.ui_points(2.5), per_row
    )


def map_track_rows(start: int, n: int, every: int, *, final: bool) -> tuple[np.ndarray, np.ndarray]:
    """Which of a block's `n` decisions (after the `start` drawn before it) re-draw the map track, as a
    mask, and the track's length at each: every `every`-th decision, and the episode's last (the whole
    flight)."""
    ends = np.arange(start + 1, start + n + 1)
    pick = ((ends - 1) % every == 0) & (ends > 1)
    if final:
        pick[-1] = True
    return pick, ends[pick]
