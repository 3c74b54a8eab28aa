"""An episode recorded as it is flown: one `add_step` per decision, drawn in blocks of consecutive states."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, Self

import numpy as np

from flightuq.envs.info_keys import WEATHER_INFO_KEYS
from flightuq.episodes.episode import FLIGHT_SERIES, Episode, SwitchEvent
from flightuq.recording.content.canvas import Drawing
from flightuq.recording.content.colors import RGBA
from flightuq.recording.content.events import EpisodeEvents, LogEvent
from flightuq.recording.content.flight import EpisodeBlock, FinalTrack

_SWITCH_VALUES = ("u_e", "u_a", "u_e_norm", "u_a_norm", "threshold")
_TERMS = len(FLIGHT_SERIES)  # where a row keeps its reward terms, after its `FLIGHT_SERIES` values
_ROW_SERIES = (*FLIGHT_SERIES, "reward_terms", *WEATHER_INFO_KEYS)  # a row's values in order


class EpisodeBuffer:
    """Per-decision rows of one episode, drawn every `flush_every` steps and at the end."""

    def __init__(
        self,
        draw: Callable[[Drawing], None],
        done: Callable[[EpisodeBuffer], None],
        key: str,
        color: RGBA | None,
        flush_every: int,
        auto_switch_events: bool,
    ) -> None:
        self._draw = draw
        self._done = done
        self.key = key
        self._color = color
        self._flush_every = flush_every
        self._auto_switch_events = auto_switch_events
        # One tuple per decision, its values in `FLIGHT_SERIES` order then its reward terms: one append per
        # step costs less than one per series (the loop calls add_step every decision).
        self._rows: list[tuple[Any, ...]] = []
        self._sent = 0
        self._last_controller: str | None = None
        self._last_time: tuple[int, float] | None = None  # of the last decision sent
        self._events: list[LogEvent] = []  # automatic switch events, drawn with their block
        self.finished = False

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if not self.finished:
            self.finish("interrupted" if exc is not None else None)

    def add_step(
        self,
        *,
        step: int,
        sim_time_s: float,
        lat_deg: float,
        lon_deg: float,
        heading_deg: float,
        altitude_m: float,
        airspeed_mps: float,
        p_d: float,
        reward: float,
        controller: str,
        action: float | None = None,
        bank_deg: float | None = None,
        nearest_detector_m: float | None = None,
        u_e: float | None = None,
        u_a: float | None = None,
        u_e_norm: float | None = None,
        u_a_norm: float | None = None,
        threshold: float | None = None,
        reward_terms: Mapping[str, float] | None = None,
        track_deg: float | None = None,
        drift_deg: float | None = None,
        turbulence_level: int | None = None,
        wind_north_mps: float | None = None,
        wind_east_mps: float | None = None,
    ) -> None:
        """One state; see `Episode` for the meaning of each value (`reward_terms`: this state's reward per
        term; a term left out of a state counts 0 there; the weather series: None where not flown)."""
        row = (
            step,
            sim_time_s,
            lat_deg,
            lon_deg,
            heading_deg,
            altitude_m,
            airspeed_mps,
            p_d,
            reward,
            controller,
            action,
            bank_deg,
            nearest_detector_m,
            u_e,
            u_a,
            u_e_norm,
            u_a_norm,
            threshold,
            reward_terms,
            track_deg,
            drift_deg,
            turbulence_level,
            wind_north_mps,
            wind_east_mps,
        )
        if self._auto_switch_events and self._last_controller not in (None, controller):
            self._events.append(LogEvent.switch(self._switch(row)))
        self._rows.append(row)
        self._last_controller = controller
        if len(self._rows) >= self._flush_every:
            self.flush()

    def _switch(self, row: tuple[Any, ...]) -> SwitchEvent:
        """The switch into `row`'s controller, with that state's uncertainties and position."""
        values = dict(zip(FLIGHT_SERIES, row, strict=False))
        shown = {k: float(values[k]) for k in _SWITCH_VALUES if values[k] is not None}
        return SwitchEvent(
            int(values["step"]),
            float(values["sim_time_s"]),
            str(self._last_controller),
            str(values["controller"]),
            shown,
            float(values["lat_deg"]),
            float(values["lon_deg"]),
        )

    def log_switch(self, event: SwitchEvent) -> None:
        self._draw(EpisodeEvents(self.key, (LogEvent.switch(event),)))

    def flush(self, *, final: bool = False, outcome: str | None = None) -> None:
        if not self._rows:
            return
        rows, self._rows = self._rows, []
        block = self._block(rows)
        self._last_time = (rows[-1][0], rows[-1][1])
        events = tuple(self._take_events(outcome))
        self._draw(EpisodeBlock(self.key, block, self._color, self._sent == 0, final, events))
        self._sent += len(block)

    def _block(self, rows: list[tuple[Any, ...]]) -> Episode:
        """The rows as an `Episode` of consecutive states; raises ValueError for a series given on some
        steps only (the block is dropped; the episode goes on)."""
        columns = {}
        for name, values in zip(_ROW_SERIES, zip(*rows, strict=True), strict=True):
            if name == "reward_terms":
                continue
            missing = values.count(None)
            if missing == 0:
                columns[name] = values
            elif missing < len(values):
                raise ValueError(f"episode {self.key}: '{name}' is given on some steps only")
        given = [row[_TERMS] or {} for row in rows]
        names = dict.fromkeys(name for terms in given for name in terms)
        terms = {name: np.array([t.get(name, 0.0) for t in given], dtype=np.float64) for name in names}
        return Episode(**columns, reward_terms=terms)

    def _take_events(self, outcome: str | None) -> list[LogEvent]:
        """The pending switch events, and the outcome at the last decision if given; clears them."""
        events, self._events = self._events, []
        if outcome is not None and self._last_time is not None:
            events.append(LogEvent.outcome(outcome, *self._last_time))
        return events

    def finish(self, outcome: str | None) -> None:
        """Draw what is buffered, the final track and the outcome."""
        if self.finished:
            return
        self.finished = True
        if self._rows:
            self.flush(final=True, outcome=outcome)
        elif self._last_time is not None:  # everything was drawn already; add the whole-flight track
            self._draw(FinalTrack(self.key, *self._last_time))
            if events := self._take_events(outcome):
                self._draw(EpisodeEvents(self.key, tuple(events)))
        self._done(self)
