"""Recorders of flown episodes (fly, demo, evaluate, deployment) and of backend comparisons."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from flightuq.episodes.episode import Episode, SwitchEvent
from flightuq.recording.base import RecorderBase
from flightuq.recording.content import colors, paths
from flightuq.recording.content.blueprint import flight_blueprint
from flightuq.recording.content.canvas import Canvas
from flightuq.recording.content.events import EpisodeEvents, LogEvent
from flightuq.recording.content.flight import Series, WholeEpisode
from flightuq.recording.content.geometry import geodesic_distance_m
from flightuq.recording.content.scene import Scene, scene_frame
from flightuq.recording.episode_buffer import EpisodeBuffer
from flightuq.recording.transport.placement import default_offload
from flightuq.scenario import Scenario


class FlightRecorder(RecorderBase):
    """Recording of flown episodes (fly, demo, evaluate, deployment): scene, tracks, series, switches.

    `path` is the `.rrd` to write (None: stream only); `connect` a viewer URL to stream to (see
    `check_connect_url`); `spawn` starts a viewer and streams to it. Timelines: `step` (decision index
    within the episode) and `sim_time` (simulated time, a duration). `offload=True` draws in a child
    process (None: `placement.default_offload`, i.e. when a core is free for it, see `OFFLOAD_ENV`).
    """

    _layout = staticmethod(flight_blueprint)

    def __init__(
        self,
        path: str | Path | None,
        *,
        recording_id: str,
        scenario: Scenario,
        application_id: str = "flightuq",
        connect: str | None = None,
        spawn: bool = False,
        spawn_port: int = 9876,
        map_track_every: int = 25,
        offload: bool | None = None,
    ) -> None:
        self.scenario = scenario
        self.frame = scene_frame(scenario)  # the local east/north frame of the scene (`/local/enu`)
        super().__init__(
            path,
            recording_id=recording_id,
            application_id=application_id,
            blueprint=type(self)._layout,
            canvas=Canvas(self.frame, max(1, int(map_track_every))),
            connect=connect,
            spawn=spawn,
            spawn_port=spawn_port,
            offload=default_offload() if offload is None else offload,
        )
        self._open_episodes: set[EpisodeBuffer] = set()
        self._draw(Scene(scenario))

    # -- episodes --------------------------------------------------------------------------------------

    def log_episode(
        self,
        episode_index: int,
        episode: Episode,
        *,
        label: str | None = None,
        color: colors.RGBA | None = None,
    ) -> str:
        """A finished episode in one go; returns its episode key. `color` replaces controller colours."""
        key = paths.episode_key(episode_index, label)
        self._draw(WholeEpisode(key, episode, color))
        return key

    def episode(
        self,
        episode_index: int,
        *,
        label: str | None = None,
        color: colors.RGBA | None = None,
        flush_every: int | None = None,
        auto_switch_events: bool = True,
    ) -> EpisodeBuffer:
        """A buffered episode: call `add_step(...)` per state, then `finish(outcome)` (or use `with`).

        Rows are drawn in blocks every `flush_every` steps (default: 25 when streaming to a viewer, so it
        follows along; 1000 when only writing a file, where fewer, larger sends cost less). With
        `auto_switch_events`, a change of `controller` between steps logs a switch event with that step's
        uncertainties and position (drawn with its block); otherwise call `log_switch` yourself.
        """
        if flush_every is None:
            flush_every = 25 if self.streaming else 1000
        key = paths.episode_key(episode_index, label)
        buffer = EpisodeBuffer(
            self._draw, self._open_episodes.discard, key, color, max(1, flush_every), auto_switch_events
        )
        self._open_episodes.add(buffer)
        return buffer

    def log_switch(self, key: str | int, event: SwitchEvent) -> None:
        """A controller switch as a TextLog (position and reason in its text), its values attached as
        components (for readback)."""
        self._log_events(key, LogEvent.switch(event))

    def log_outcome(self, key: str | int, outcome: str, *, step: int, sim_time_s: float) -> None:
        self._log_events(key, LogEvent.outcome(outcome, step, sim_time_s))

    def log_event(
        self, key: str | int, text: str, *, step: int, sim_time_s: float, level: str = "INFO"
    ) -> None:
        """Any other rare event of an episode (a failure message, a note from deployment)."""
        self._log_events(key, LogEvent.note(text, step, sim_time_s, level))

    def _log_events(self, key: str | int, *events: LogEvent) -> None:
        self._draw(EpisodeEvents(paths.episode_key(key) if isinstance(key, int) else key, events))

    def _flush_buffers(self) -> None:
        for buffer in list(self._open_episodes):
            buffer.flush()

    def close(self, *, interrupted_by: BaseException | None = None) -> None:
        if not self._closed:
            for buffer in list(self._open_episodes):
                buffer.finish("interrupted" if interrupted_by is not None else None)
        super().close(interrupted_by=interrupted_by)


class CompareRecorder(FlightRecorder):
    """Compare runs: the same episode flown by several backends, tracks side by side and their divergence."""

    _layout = staticmethod(functools.partial(flight_blueprint, compare=True))

    def log_comparison(self, episode_index: int, episodes: Mapping[str, Episode]) -> dict[str, np.ndarray]:
        """Log each backend's episode (coloured by backend) and the geodesic distance in metres between the
        first backend's track and each other one's at the same decision. Returns those distances."""
        if len(episodes) < 2:
            raise ValueError(f"log_comparison needs at least two backends, got {list(episodes)}")
        names = list(episodes)
        for i, name in enumerate(names):
            color = colors.BACKEND_COLORS[i % len(colors.BACKEND_COLORS)]
            self.log_episode(episode_index, episodes[name], label=name, color=color)
        ref = episodes[names[0]]
        out = {}
        for name in names[1:]:
            other = episodes[name]
            n = min(len(ref), len(other))
            dist = geodesic_distance_m(ref.lat_deg[:n], ref.lon_deg[:n], other.lat_deg[:n], other.lon_deg[:n])
            entity = f"{paths.DIVERGENCE}/{name}_vs_{names[0]}/{paths.episode_key(episode_index)}"
            self._draw(Series(entity, ref.step[:n], ref.sim_time_s[:n], dist))
            out[name] = dist
        return out
