"""Aircraft state shared by every dynamics backend and the task.

Fields are numpy arrays of shape (n,) for n aircraft, or plain floats for a single aircraft (the single env's fast
path); the task's formulas accept either (see `flightuq.numeric`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

_WEATHER = {"weather": True}  # marks the weather's fields


@dataclass
class AircraftState:
    """Positions on WGS84 and the flight quantities the task and recordings read.

    heading_deg is the true heading, clockwise from north, wrapped to [-180, 180).
    """

    lat_deg: Any
    lon_deg: Any
    heading_deg: Any
    altitude_m: Any
    airspeed_mps: Any
    bank_deg: Any
    # Per aircraft: None, or the reason the flight failed (JSBSim guards: "nan", "attitude", ...).
    failure: list[str | None] | None = None
    # Weather, None in still air (then the wind is calm, the track is the heading, the level 0): the episode's
    # steady wind (the vector it blows towards, m/s), the ground track at the state (true, deg) and the
    # turbulence level (MIL-F-8785C, see dynamics/weather.py) flown through in the decision that led here.
    wind_north_mps: Any = field(default=None, metadata=_WEATHER)
    wind_east_mps: Any = field(default=None, metadata=_WEATHER)
    track_deg: Any = field(default=None, metadata=_WEATHER)
    turbulence_level: Any = field(default=None, metadata=_WEATHER)
    # The episode's turbulence cells, (n, cells, 4) float64 (lat, lon, radius, level; see dynamics/weather.py),
    # also for a single aircraft; (n, 0, 4) in a scenario without cells.
    cells: Any = field(default=None, metadata=_WEATHER)

    @property
    def n(self) -> int:
        return self.lat_deg.shape[0] if isinstance(self.lat_deg, np.ndarray) else 1

    def scalar(self, name: str) -> float:
        """Field `name` of the first (or only) aircraft as a float."""
        v = getattr(self, name)
        return float(v[0]) if isinstance(v, np.ndarray) else float(v)

    def take(self, idx: np.ndarray | slice | int) -> AircraftState:
        """The state of a subset of aircraft (a copy)."""
        sel = np.atleast_1d(np.arange(self.n)[idx])
        fail = None if self.failure is None else [self.failure[i] for i in sel]
        weather = {f: np.array(v[sel]) for f in WEATHER_FIELDS if (v := getattr(self, f)) is not None}
        return AircraftState(
            *(np.array(getattr(self, f)[sel]) for f in FLIGHT_FIELDS), failure=fail, **weather
        )

    def put(self, idx: np.ndarray, other: AircraftState) -> None:
        """Overwrite aircraft `idx` with `other` (same length as idx), in place."""
        for f in FLIGHT_FIELDS:
            getattr(self, f)[idx] = getattr(other, f)
        for f in WEATHER_FIELDS:
            if (mine := getattr(self, f)) is not None:
                mine[idx] = getattr(other, f)
        if self.failure is not None:
            for j, i in enumerate(np.atleast_1d(idx)):
                self.failure[i] = None if other.failure is None else other.failure[j]


# The flight quantities every state has (its fields without a default, in order), and the weather's (None in
# still air): what copying, saving and reporting a state goes through.
FLIGHT_FIELDS = tuple(f.name for f in dataclasses.fields(AircraftState) if f.default is dataclasses.MISSING)
WEATHER_FIELDS = tuple(f.name for f in dataclasses.fields(AircraftState) if f.metadata.get("weather"))


class Dynamics(Protocol):
    """What a backend provides to the task: fly n aircraft through one decision at a time."""

    n: int

    def reset(
        self,
        lat_deg: float,
        lon_deg: float,
        heading_deg: float,
        seed: int | None = None,
        wind: tuple[float, float] | None = None,
        cells: np.ndarray | None = None,
    ) -> AircraftState:
        """Place the aircraft (trimmed, at the scenario's altitude and airspeed) and return its state.

        `wind`: the episode's steady wind as the (north, east) m/s it blows towards, None for calm.
        `cells`: the episode's turbulence cells, (1, cells, 4) (`Weather.episode_cells`); passed only where
        the scenario has cells.
        Single-aircraft backends (what `HeadingEnv` drives) get floats and may return float or (1,)-array state.
        """
        ...

    def step(self, heading_change_deg: float, disturbance: list[float] | None = None) -> AircraftState:
        """Command target heading = current heading + change, fly one decision interval, return the state.

        `disturbance`: the env's U[0,1) draws for this decision's turbulence (`Weather.decision_draws` of
        them, None in a scenario without turbulence). The kinematic model turns them into its calibrated
        disturbance; JSBSim flies its own seeded turbulence and ignores them (the env draws them either way,
        so both backends see the same detection draws).
        """
        ...
