"""What the reward terms and termination conditions read after each decision."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from flightuq.dynamics.state import AircraftState
from flightuq.task.geometry import Geometry


@dataclass
class DecisionContext:
    """One decision's outcome, filled in by `Task.evaluate`: arrays of shape (n,), or scalars for one aircraft."""

    state: AircraftState
    geometry: Geometry
    decisions: Any  # decisions taken so far, this one included
    p_d: Any  # combined detection probability at the new position
    detected: Any  # bool: sampled detection
    success: Any  # bool: goal line crossed (and not detected)
    failure: Any  # bool: the dynamics backend reported a failure
