"""The paper's simplified dynamics, vectorised over n aircraft: constant altitude and speed, a turn per decision.

Within one decision of length T at speed V the aircraft flies a planar path made of
  1. a straight leg of `turn_lag_s` (the roll-in before the heading starts to move),
  2. a constant-rate arc that turns by the commanded change Δ, and
  3. a straight leg at the new heading for the rest of the interval.
`turn_model = "coordinated"` turns at the coordinated-turn rate ω = g·tan(bank_limit)/V (what the JSBSim
autopilot flies, with the lag calibrated against it); `"uniform"` is the paper's model, the heading moving at the
constant rate Δ/T over the whole interval with no lag. A turn that does not fit in the interval stops where time
runs out. The path's chord is then flown as one WGS84 geodesic, and the heading on arrival is the geodesic's
arrival azimuth plus the part of the turn the chord does not contain, so meridian convergence is accounted for.

Weather (`dynamics/weather.py`): the aircraft flies that path through the air; a steady wind carries it a further
wind × T over the ground, added to the chord in the local tangent plane (exact for a steady wind to well below
a metre over a decision's kilometre). In turbulence the decision's end is disturbed by the calibrated spreads of
`dynamics/turbulence.py` (heading, along- and cross-track position, at the level where the decision starts), and
the aircraft may upset. A still-air scenario takes none of these steps: its flights are bit-identical to the
model without weather.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flightuq.dynamics.state import AircraftState
from flightuq.dynamics.turbulence import UPSET_REASON, TurbulenceResponse
from flightuq.dynamics.weather import Weather
from flightuq.geodesy import T, forward, wrap_deg
from flightuq.numeric import namespace
from flightuq.scenario import Scenario

STANDARD_GRAVITY = 9.80665  # m/s²


class KinematicModel:
    """Pure propagation: state + heading change -> state one decision later (arrays, or floats for n = 1)."""

    def __init__(self, scenario: Scenario) -> None:
        ac = scenario.aircraft
        self.speed = ac.airspeed_mps
        self.altitude = ac.altitude_m
        self.interval = scenario.timing.decision_interval_s
        self.uniform = scenario.kinematic.turn_model == "uniform"
        self.lag = 0.0 if self.uniform else min(scenario.kinematic.turn_lag_s, self.interval)
        self.bank_limit_deg = ac.bank_limit_deg
        self.turn_rate_deg_s = math.degrees(
            STANDARD_GRAVITY * math.tan(math.radians(ac.bank_limit_deg)) / self.speed
        )
        self.weather = Weather(scenario)
        self.turbulence = TurbulenceResponse.for_scenario(scenario) if self.weather.has_turbulence else None

    def initial_state(
        self,
        lat_deg: T,
        lon_deg: T,
        heading_deg: T,
        wind: tuple[T, T] | None = None,
        cells: np.ndarray | None = None,
    ) -> AircraftState:
        """Level, unbanked, at the scenario's altitude and speed. Floats in give a float (single) state.

        `wind` (north, east m/s, the vector it blows towards) is needed where the scenario has weather;
        `cells` ((n, cells, 4), `Weather.episode_cells`) where it has turbulence cells."""
        if isinstance(lat_deg, np.ndarray):
            lat = np.array(lat_deg, dtype=np.float64)
            state = AircraftState(
                lat,
                np.array(lon_deg, dtype=np.float64),
                wrap_deg(np.array(heading_deg, np.float64)),
                np.full_like(lat, self.altitude),
                np.full_like(lat, self.speed),
                np.zeros_like(lat),
            )
        else:
            state = AircraftState(
                float(lat_deg), float(lon_deg), wrap_deg(float(heading_deg)), self.altitude, self.speed, 0.0
            )
        if not self.weather.still_air:
            assert wind is not None, "a scenario with weather needs the episode's wind"
            xp = namespace(state.lat_deg)
            state.wind_north_mps, state.wind_east_mps = wind
            state.track_deg = self._track(state.heading_deg, *wind)
            # No decision flown yet, so no turbulence flown through.
            state.turbulence_level = np.zeros(state.n, np.int64) if xp is np else 0
            assert cells is not None or not self.weather.cells, "a scenario with cells needs the episode's"
            state.cells = np.zeros((state.n, 0, 4)) if cells is None else np.asarray(cells, np.float64)
        return state

    def _track(self, heading_deg: T, wind_north: T, wind_east: T) -> T:
        """Ground track of air velocity (airspeed along the heading) + wind."""
        xp = namespace(heading_deg)
        h = xp.radians(heading_deg)
        v = self.speed
        return xp.degrees(xp.arctan2(v * xp.sin(h) + wind_east, v * xp.cos(h) + wind_north))

    def propagate(
        self, state: AircraftState, heading_change_deg: T, disturbance: np.ndarray | list | None = None
    ) -> AircraftState:
        """The state one decision later. `disturbance`: four U(0,1) draws per aircraft for turbulence
        ((n, 4), or a list for a float state), needed where the scenario has turbulence."""
        xp = namespace(state.lat_deg)
        change = heading_change_deg
        v, total = self.speed, self.interval
        if self.uniform:
            turn_time = total + 0.0 * change
            turned = change
            bank = xp.degrees(xp.arctan(xp.radians(change / total) * v / STANDARD_GRAVITY))
        else:
            needed = xp.abs(change) / self.turn_rate_deg_s
            turn_time = xp.minimum(needed, total - self.lag)
            turned = xp.sign(change) * self.turn_rate_deg_s * turn_time
            bank = xp.where(needed > turn_time, xp.sign(change) * self.bank_limit_deg, 0.0)
        theta = xp.radians(turned)
        sin_t, cos_t = xp.sin(theta), xp.cos(theta)
        arc = v * turn_time
        # Arc displacement in the frame (along initial heading, to its right): s·sin θ/θ and s·(1-cos θ)/θ,
        # the latter as s·(θ/2)·sinc²(θ/2) (1 - cos θ = 2 sin²(θ/2)) so small turns lose no precision.
        straight_flight = theta == 0.0
        sin_t_over_t = xp.where(straight_flight, 1.0, sin_t / xp.where(straight_flight, 1.0, theta))
        half_sinc = xp.sinc(theta / (2.0 * xp.pi))
        straight = v * (total - self.lag - turn_time)
        along = v * self.lag + arc * sin_t_over_t + straight * cos_t
        right = arc * 0.5 * theta * half_sinc * half_sinc + straight * sin_t
        if self.weather.still_air:
            chord_turn = xp.degrees(xp.arctan2(right, along))
            lat, lon, arrival_az = forward(
                state.lat_deg, state.lon_deg, state.heading_deg + chord_turn, xp.hypot(along, right)
            )
            return AircraftState(
                lat,
                lon,
                wrap_deg(arrival_az + (turned - chord_turn)),
                state.altitude_m,
                state.airspeed_mps,
                bank,
            )
        return self._propagate_in_weather(state, along, right, turned, bank, disturbance)

    def _propagate_in_weather(
        self,
        state: AircraftState,
        along: T,
        right: T,
        turned: T,
        bank: T,
        disturbance: np.ndarray | list | None,
    ) -> AircraftState:
        """The chord (along, right) flown through the air, plus the wind's drift and turbulence."""
        xp = namespace(state.lat_deg)
        h = xp.radians(state.heading_deg)
        sin_h, cos_h = xp.sin(h), xp.cos(h)
        wn, we, total = state.wind_north_mps, state.wind_east_mps, self.interval
        along = along + (wn * cos_h + we * sin_h) * total
        right = right + (we * cos_h - wn * sin_h) * total
        d_heading = 0.0
        upset: Any = False if xp is not np else np.zeros(state.n, dtype=bool)
        level = self.weather.level(state.lat_deg, state.lon_deg, state.cells)
        if self.turbulence is not None:
            assert disturbance is not None, "a scenario with turbulence needs the decision's draws"
            d_heading, d_along, d_cross, upset = self.turbulence.disturbance(level, disturbance)
            along, right = along + d_along, right + d_cross
        chord_turn = xp.degrees(xp.arctan2(right, along))
        lat, lon, arrival_az = forward(
            state.lat_deg, state.lon_deg, state.heading_deg + chord_turn, xp.hypot(along, right)
        )
        heading = wrap_deg(arrival_az + (turned - chord_turn) + d_heading)
        # None where no aircraft upset: the task then reads no per-aircraft list (as in still air).
        if xp is np:
            failure = [UPSET_REASON if u else None for u in upset] if upset.any() else None
        else:
            failure = [UPSET_REASON] if upset else None
        return AircraftState(
            lat,
            lon,
            heading,
            state.altitude_m,
            state.airspeed_mps,
            bank,
            failure=failure,
            wind_north_mps=wn,
            wind_east_mps=we,
            track_deg=wrap_deg(self._track(heading, wn, we)),
            turbulence_level=level,
            cells=state.cells,
        )


class KinematicDynamics:
    """`Dynamics` backend over `KinematicModel` for one aircraft (float state: the single env's fast path)."""

    n = 1

    def __init__(self, scenario: Scenario) -> None:
        self.model = KinematicModel(scenario)
        self.state: AircraftState | None = None

    def reset(
        self,
        lat_deg: float,
        lon_deg: float,
        heading_deg: float,
        seed: int | None = None,
        wind: tuple[float, float] | None = None,
        cells: np.ndarray | None = None,
    ) -> AircraftState:
        self.state = self.model.initial_state(float(lat_deg), float(lon_deg), float(heading_deg), wind, cells)
        return self.state

    def step(self, heading_change_deg: float, disturbance: list[float] | None = None) -> AircraftState:
        assert self.state is not None, "reset() before step()"
        self.state = self.model.propagate(self.state, heading_change_deg, disturbance)
        return self.state
