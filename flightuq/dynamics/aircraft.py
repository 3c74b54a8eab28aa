"""Aircraft the JSBSim backend supports: stock JSBSim models with flightuq's own autopilot system."""

from __future__ import annotations

SUPPORTED_AIRCRAFT: tuple[str, ...] = ("c172p", "c310")
