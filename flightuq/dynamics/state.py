"""Aircraft state shared by every dynamics backend and the task: arrays of shape (n,), one per aircraft."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class AircraftState:
    """Positions on WGS84 and the flight quantities the task and recordings read.

    heading_deg is the true heading, clockwise from north, wrapped to [-180, 180).
    """

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    heading_deg: np.ndarray
    altitude_m: np.ndarray
    airspeed_mps: np.ndarray
    bank_deg: np.ndarray
    # Per aircraft: None, or the reason the flight failed (JSBSim guards: "nan", "attitude", ...).
    failure: list[str | None] | None = None

    @property
    def n(self) -> int:
        return self.lat_deg.shape[0]

    def take(self, idx: np.ndarray | slice | int) -> AircraftState:
        """The state of a subset of aircraft (a copy)."""
        sel = np.atleast_1d(np.arange(self.n)[idx])
        fail = None if self.failure is None else [self.failure[i] for i in sel]
        return AircraftState(
            *(np.array(getattr(self, f)[sel]) for f in _ARRAY_FIELDS), failure=fail
        )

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

    def reset(self, lat_deg: np.ndarray, lon_deg: np.ndarray, heading_deg: np.ndarray,
              seed: int | None = None) -> AircraftState:
        """Place the aircraft (trimmed, at the scenario's altitude and airspeed) and return their state."""
        ...

    def step(self, heading_change_deg: np.ndarray) -> AircraftState:
        """Command target heading = current heading + change, fly one decision interval, return the state."""
        ...
