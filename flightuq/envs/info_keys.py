"""The per-state values of every flightuq env's `info` that a flown episode keeps, by name: the episode loops
and the env's live recording read them (the env's docstring, "Info", says what each means)."""

from __future__ import annotations

from flightuq.dynamics.state import FLIGHT_FIELDS

# Where and how the aircraft flew, and how close to detection (the position is where it was when it decided).
STATE_INFO_KEYS = ("sim_time_s", *FLIGHT_FIELDS, "p_d", "nearest_detector_m")
# The weather flown through: ground track and drift from the heading (deg), the MIL-F-8785C turbulence level,
# and the episode's steady wind as the vector it blows towards (m/s). An env that reports none flies still air.
WEATHER_INFO_KEYS = ("track_deg", "drift_deg", "turbulence_level", "wind_north_mps", "wind_east_mps")
