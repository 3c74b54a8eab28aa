"""Aircraft state shared by every dynamics backend and the task.

Fields are numpy arrays of shape (n,) for n aircraft, or plain floats for a single aircraft (the single env's fast
path); the task's formulas accept either (see `flightuq.numeric`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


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
        return AircraftState(*(np.array(getattr(self, f)[sel]) for f in _ARRAY_FIELDS), failure=fail)

    def put(self, idx: np.ndarray, other: AircraftState) -> None:
        """Overwrite aircraft `idx` with `other` (same length as idx), in place."""
        for f in _ARRAY_FIELDS:
            getattr(self, f)[idx] = getattr(other, f)
        if self.failure is not None:
            for j, i in enumerate(np.atleast_1d(idx)):
                self.failure[i] = None if other.failure is None else other.failure[j]


_ARRAY_FIELDS = ("lat_deg", "lon_deg", "heading_deg", "altitude_m", "airspeed_mps", "bank_deg")


class Dynamics(Protocol):
    """What a backend provides to the task: fly n aircraft through one decision at a time."""

    n: int

    def reset(
        self, lat_deg: float, lon_deg: float, heading_deg: float, seed: int | None = None
    ) -> AircraftState:
        """Place the aircraft (trimmed, at the scenario's altitude and airspeed) and return its state.

        Single-aircraft backends (what `HeadingEnv` drives) get floats and may return float or (1,)-array state.
        """
        ...

    def step(self, heading_change_deg: float) -> AircraftState:
        """Command target heading = current heading + change, fly one decision interval, return the state."""
        ...
