"""JSBSim backend: one stock JSBSim aircraft flown by flightuq's autopilot (`aircraft/systems/`).

Each decision sets the autopilot's target heading to the current heading plus the commanded change and runs
the FDM for one decision interval at the scenario's FDM rate. The autopilot (bank-to-turn heading hold,
altitude hold, airspeed hold) and the failure guards run inside JSBSim at FDM rate; Python only sets
targets, runs frames and reads the state, so a decision costs about as much as the bare `fdm.run()` loop.

Weather (`dynamics/weather.py`, docs/weather.md): the episode's steady wind is part of the initial condition, so
the aircraft is trimmed at the scenario's true airspeed relative to the moving air mass from the first frame;
turbulence is JSBSim's MIL-F-8785C Dryden model at the level of the aircraft's position, updated once per
simulated second and seeded from the reset's seed. A still-air scenario writes none of these properties.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import jsbsim
import numpy as np

from flightuq.dynamics.jsbsim_overlay import check_model, prepare_model
from flightuq.dynamics.state import FLIGHT_FIELDS, WEATHER_FIELDS, AircraftState
from flightuq.dynamics.weather import Weather
from flightuq.errors import FlightUQError
from flightuq.scenario import Scenario, load_scenario

FT_PER_M = 1.0 / 0.3048
KT_PER_MPS = 3600.0 / 1852.0
FPS_PER_KT = 1852.0 / 3600.0 * FT_PER_M

# JSBSim's turbulence model number for MIL-F-8785C Dryden (FGWinds::ttMilspec); 0 is none.
TURB_MILSPEC = 3
# Wind at 20 ft AGL per MIL-F-8785C level, FGWinds' reference values: light 15 kt, moderate 30 kt, severe
# 45 kt. It only sets the intensity below 2000 ft AGL (blended into the level's table between 1000 and
# 2000 ft); above 2000 ft, where every bundled scenario flies, the level alone sets it.
_W20_KT = {0: 0.0, 1: 15.0, 2: 15.0, 3: 15.0, 4: 30.0, 5: 30.0, 6: 45.0, 7: 45.0}

# Failure guards (see flightuq_autopilot.xml, which latches the first one seen at FDM rate).
MAX_BANK_DEG = 75.0  # the autopilot never commands more than the scenario's limit (<= 60)
MAX_PITCH_DEG = 45.0
MAX_ALTITUDE_LOSS_M = 300.0  # below the target altitude; the hold keeps within 30 m
MAX_NZ = 3.8  # normal-category limit load factor
MIN_NZ = -1.52
GUARD_REASONS = {1: "attitude", 2: "altitude", 3: "overload"}
NONFINITE_REASON = "nan"

# Trim attempts, each bounded by JSBSim's own iteration limit: full trim, then longitudinal only.
_TRIM_MODES = (1, 0)
_CONTROL_AXES = (("elevator", "pitch"), ("aileron", "roll"), ("rudder", "yaw"))
_MAX_ENGINES = 4


class TrimError(FlightUQError):
    """JSBSim found no steady flight for the scenario's altitude and airspeed."""


@dataclass
class HoldPeaks:
    """Largest hold errors over the last decision interval (every FDM frame, not only its end)."""

    altitude_error_m: float
    airspeed_error_mps: float
    bank_deg: float


class JSBSimDynamics:
    """`Dynamics` (n = 1) over one JSBSim FDM, reused across resets.

    Raises `ScenarioError` for an aircraft without flightuq gains and `TrimError` when the scenario's
    altitude and airspeed cannot be trimmed.
    """

    n = 1

    def __init__(self, scenario: str | Scenario) -> None:
        self.scenario = load_scenario(scenario)
        ac, timing = self.scenario.aircraft, self.scenario.timing
        check_model(ac.model)
        self.frames_per_decision = max(1, round(timing.decision_interval_s * timing.fdm_rate_hz))
        # Guards are read once per simulated second so a failure ends the interval early.
        self._chunk = max(1, min(self.frames_per_decision, round(timing.fdm_rate_hz)))
        self.fdm = _load_fdm(ac.model, 1.0 / timing.fdm_rate_hz)
        self.target_heading_deg = 0.0
        self.peaks = HoldPeaks(0.0, 0.0, 0.0)
        self._last_finite: AircraftState | None = None
        self.weather = Weather(self.scenario)
        self.wind_mps = (0.0, 0.0)  # the episode's steady wind (north, east), the vector it blows towards
        self.turbulence_level = 0  # the level JSBSim flies now
        self.cells = np.zeros((1, 0, 4))  # the episode's turbulence cells (dynamics/weather.py)
        self._level_peak = 0  # the largest level flown in the current decision

    # ----------------------------------------------------------------------------------------------
    # Dynamics protocol

    def reset(
        self,
        lat_deg: np.ndarray | float,
        lon_deg: np.ndarray | float,
        heading_deg: np.ndarray | float,
        seed: int | None = None,
        wind: tuple[float, float] | None = None,
        cells: np.ndarray | None = None,
    ) -> AircraftState:
        """Trimmed straight and level flight at the scenario's altitude and true airspeed.

        `wind`: the episode's steady wind, (north, east) m/s it blows towards; None is calm. The aircraft flies
        its heading at the true airspeed through the moving air, so its ground velocity is that plus the wind.
        """
        fdm, ac = self.fdm, self.scenario.aircraft
        lat, lon, heading = (_first(v) for v in (lat_deg, lon_deg, heading_deg))
        north, east = (0.0, 0.0) if wind is None else (_first(wind[0]) + 0.0, _first(wind[1]) + 0.0)
        self.wind_mps = (north, east)
        self.cells = np.zeros((1, 0, 4)) if cells is None else np.asarray(cells, np.float64)
        fdm["flightuq/ap/engage"] = 0
        if seed is not None:
            fdm["simulation/randomseed"] = int(seed) % (2**31 - 1)
        if self.weather.has_turbulence:
            self._set_turbulence(0)  # none while trimming: the trim is for the steady air
        _wipe_initial_conditions(fdm)
        for name, value in (
            ("ic/h-sl-ft", ac.altitude_m * FT_PER_M),
            ("ic/vt-kts", ac.airspeed_mps * KT_PER_MPS),
            ("ic/lat-geod-deg", lat),
            ("ic/long-gc-deg", lon),
            ("ic/psi-true-deg", heading % 360.0),
            ("ic/gamma-deg", 0.0),
            ("ic/phi-deg", 0.0),
            ("ic/beta-deg", 0.0),
        ):
            fdm[name] = value
        if north != 0.0 or east != 0.0:
            _set_initial_wind(fdm, north, east, ac.airspeed_mps, heading)
        for cmd, trim in _CONTROL_AXES:
            fdm[f"fcs/{cmd}-cmd-norm"] = 0.0
            fdm[f"fcs/{trim}-trim-cmd-norm"] = 0.0
        for i in range(_MAX_ENGINES):
            # Trim iterates from the current controls: start every reset from the same ones, so a reused
            # FDM gives the bit-identical trim a fresh one does.
            fdm[f"fcs/throttle-cmd-norm[{i}]"] = 0.0
            fdm[f"fcs/mixture-cmd-norm[{i}]"] = 1.0
            fdm[f"fcs/advance-cmd-norm[{i}]"] = 1.0
        fdm["gear/gear-cmd-norm"] = 0.0
        fdm["propulsion/magneto_cmd"] = 3
        # Constant mass and balance, as the task assumes: burning fuel for an hour and more moves the
        # centre of gravity enough to change the trim the hold has to find (measured on the 737).
        fdm["propulsion/fuel_freeze"] = 1
        fdm.reset_to_initial_conditions(0)
        # reset_to_initial_conditions stops the engines (trim needs thrust) and sets every property the
        # system files declare back to its declared value, so the targets are set after it.
        fdm["propulsion/set-running"] = -1
        self._set_targets()
        self._trim()
        # Move the trimmed deflections into the pilot commands so the autopilot, which writes the trim
        # inputs, starts from zero correction with its integrators at rest.
        for cmd, trim in _CONTROL_AXES:
            fdm[f"fcs/{cmd}-cmd-norm"] = fdm[f"fcs/{cmd}-cmd-norm"] + fdm[f"fcs/{trim}-trim-cmd-norm"]
            fdm[f"fcs/{trim}-trim-cmd-norm"] = 0.0
        fdm["flightuq/ap/throttle-trim"] = fdm["fcs/throttle-cmd-norm"]
        fdm["flightuq/guard/code"] = 0
        self.target_heading_deg = _wrap(heading)
        fdm["flightuq/ap/heading-target-deg"] = self.target_heading_deg
        fdm["flightuq/ap/engage"] = 1
        if self.weather.has_turbulence:
            # Seeded after the trim, which draws nothing with the turbulence off, so the episode's turbulence
            # depends on the seed alone, whatever the FDM flew before. FGWinds keeps its own generator.
            if seed is not None:
                fdm["atmosphere/randomseed"] = int(seed) % (2**31 - 1)
            self._set_turbulence(self.weather.level(lat, lon, self.cells))
        self._level_peak = 0  # no decision flown yet
        self._clear_peaks()
        state = self._read_state()
        if state.failure is not None and state.failure[0] is not None:
            raise TrimError(f"aircraft.model '{ac.model}': JSBSim trim gave a non-finite state")
        self._last_finite = state
        return state

    def step(
        self, heading_change_deg: np.ndarray | float, disturbance: Sequence[float] | np.ndarray | None = None
    ) -> AircraftState:
        """Target heading = current heading + change; fly one decision interval (shorter on a failure).

        A non-finite change holds the current heading. `peaks` then holds the interval's largest hold errors.
        `disturbance` (the env's draws for the kinematic model's turbulence) is ignored: JSBSim flies its own.
        """
        fdm = self.fdm
        change = _first(heading_change_deg)
        current = fdm["attitude/psi-deg"]
        self.target_heading_deg = _wrap(current + change if math.isfinite(change) else current)
        fdm["flightuq/ap/heading-target-deg"] = self.target_heading_deg
        self._clear_peaks()
        zones = bool(self.weather.zones or self.weather.cells)
        self._level_peak = 0 if zones else self.turbulence_level
        remaining = self.frames_per_decision
        while remaining > 0:
            if zones:
                # The level where the aircraft is, once per simulated second (the chunk the guards are read
                # at): 50 m of flight at 50 m/s (140 m for the 737) against zones kilometres across, and one
                # geodesic per zone costs far less than the chunk's 120 FDM frames.
                level = self.weather.level(
                    fdm["position/lat-geod-deg"], fdm["position/long-gc-deg"], self.cells
                )
                if level != self.turbulence_level:
                    self._set_turbulence(level)
                self._level_peak = max(self._level_peak, level)
            n = min(self._chunk, remaining)
            for _ in range(n):
                fdm.run()
            remaining -= n
            if fdm["flightuq/guard/code"] != 0 or not math.isfinite(fdm["position/h-sl-ft"]):
                break
        self.peaks = HoldPeaks(
            fdm["flightuq/monitor/peak-altitude-error-ft"] / FT_PER_M,
            fdm["flightuq/monitor/peak-airspeed-error-kt"] / KT_PER_MPS,
            fdm["flightuq/monitor/peak-bank-deg"],
        )
        state = self._read_state()
        if state.failure[0] == NONFINITE_REASON:
            # Never hand a NaN on: report the last finite state with the failure.
            assert self._last_finite is not None
            state = AircraftState(
                *(np.array(getattr(self._last_finite, f)) for f in FLIGHT_FIELDS),
                failure=[NONFINITE_REASON],
                **{f: np.array(getattr(self._last_finite, f)) for f in WEATHER_FIELDS},
            )
        else:
            self._last_finite = state
        return state

    # ----------------------------------------------------------------------------------------------

    @property
    def sim_time_s(self) -> float:
        return self.fdm.get_sim_time()

    def _read_state(self) -> AircraftState:
        fdm = self.fdm
        values = (
            fdm["position/lat-geod-deg"],
            fdm["position/long-gc-deg"],
            fdm["attitude/psi-deg"],
            fdm["position/h-sl-meters"],
            fdm["velocities/vtrue-fps"] * 0.3048,
            fdm["attitude/phi-deg"],
            fdm["velocities/v-north-fps"],
            fdm["velocities/v-east-fps"],
        )
        if not all(math.isfinite(v) for v in values):
            reason: str | None = NONFINITE_REASON
        else:
            reason = GUARD_REASONS.get(int(fdm["flightuq/guard/code"]))
        lat, lon, psi, alt, tas, phi, v_north, v_east = values
        north, east = self.wind_mps
        return AircraftState(
            np.array([lat]),
            np.array([_wrap(lon)]),
            np.array([_wrap(psi)]),
            np.array([alt]),
            np.array([tas]),
            np.array([phi]),
            failure=[reason],
            wind_north_mps=np.array([north]),
            wind_east_mps=np.array([east]),
            # True ground track: the heading plus the wind's (and the turbulence's) drift.
            track_deg=np.array([_wrap(math.degrees(math.atan2(v_east, v_north)))]),
            turbulence_level=np.array([self._level_peak], dtype=np.int64),
            cells=self.cells,
        )

    def _set_turbulence(self, level: int) -> None:
        """Fly JSBSim's MIL-F-8785C Dryden turbulence at `level` (0: none) from the next frame on."""
        fdm = self.fdm
        level = int(level)
        fdm["atmosphere/turb-type"] = TURB_MILSPEC if level > 0 else 0
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = _W20_KT[level] * FPS_PER_KT
        fdm["atmosphere/turbulence/milspec/severity"] = level
        self.turbulence_level = level

    def _set_targets(self) -> None:
        fdm, ac = self.fdm, self.scenario.aircraft
        fdm["flightuq/ap/bank-limit-rad"] = math.radians(ac.bank_limit_deg)
        fdm["flightuq/ap/altitude-target-ft"] = ac.altitude_m * FT_PER_M
        fdm["flightuq/ap/airspeed-target-kt"] = ac.airspeed_mps * KT_PER_MPS
        fdm["flightuq/guard/max-bank-deg"] = MAX_BANK_DEG
        fdm["flightuq/guard/max-pitch-deg"] = MAX_PITCH_DEG
        fdm["flightuq/guard/min-altitude-ft"] = (ac.altitude_m - MAX_ALTITUDE_LOSS_M) * FT_PER_M
        fdm["flightuq/guard/max-nz"] = MAX_NZ
        fdm["flightuq/guard/min-nz"] = MIN_NZ

    def _clear_peaks(self) -> None:
        for name in ("altitude-error-ft", "airspeed-error-kt", "bank-deg"):
            self.fdm[f"flightuq/monitor/peak-{name}"] = 0.0

    def _trim(self) -> None:
        fdm = self.fdm
        for mode in _TRIM_MODES:
            try:
                with _quiet_stdout():
                    fdm.do_trim(mode)
                return
            except jsbsim.TrimFailureError:
                fdm.reset_to_initial_conditions(0)
                fdm["propulsion/set-running"] = -1
                self._set_targets()
        ac = self.scenario.aircraft
        raise TrimError(
            f"{self.scenario.source}: JSBSim cannot trim the {ac.model} in level flight at "
            f"aircraft.altitude_m = {ac.altitude_m:g} and aircraft.airspeed_mps = {ac.airspeed_mps:g}; "
            "choose values inside the aircraft's envelope"
        )


# JSBSim's initial-condition object keeps its state between resets (a trim writes the trimmed attitude and
# velocity back into it) and derives each new setting from that state, e.g. a new bank angle from the Euler
# angles of the stored quaternion, so the same settings after different episodes differ in the last bits.
# Zeroing the attitude, velocities and rates first (a few passes, until the Euler round trip is exact)
# makes every reset start from the same state.
_IC_WIPE = (
    "ic/lat-geod-rad",
    "ic/long-gc-rad",
    "ic/h-sl-ft",
    "ic/u-fps",
    "ic/v-fps",
    "ic/w-fps",
    "ic/p-rad_sec",
    "ic/q-rad_sec",
    "ic/r-rad_sec",
    "ic/phi-rad",
    "ic/theta-rad",
    "ic/psi-true-rad",
    "ic/alpha-rad",
    "ic/beta-rad",
    "ic/gamma-rad",
    "ic/vw-mag-fps",
    "ic/vw-dir-deg",
)
_IC_WIPE_MAX_PASSES = 8


def _wipe_initial_conditions(fdm: jsbsim.FGFDMExec) -> int:
    """Zero the IC until a pass changes nothing; returns the passes it took."""
    before = None
    for n in range(1, _IC_WIPE_MAX_PASSES + 1):
        for name in _IC_WIPE:
            fdm[name] = 0.0
        after = tuple(fdm[name] for name in _IC_WIPE)
        if after == before:
            return n
        before = after
    return _IC_WIPE_MAX_PASSES


def _set_initial_wind(
    fdm: jsbsim.FGFDMExec, north: float, east: float, tas_mps: float, heading: float
) -> None:
    """Put a steady wind (m/s, the vector it blows towards) into the IC that holds the airspeed along the heading.

    The IC's wind components are read-only; its magnitude and direction are not. Setting the wind keeps the IC's
    ground velocity, so the ground velocity is then set to the air velocity plus the wind, which keeps the wind
    (JSBSim's IC then reports a true airspeed of |ground + wind| and a sideslip, but the FDM it starts is what
    is set: ground - wind relative to the air, along the heading, at the airspeed; trim keeps that).
    reset_to_initial_conditions copies the IC's wind into the atmosphere, so the wind is there from the first
    frame, and the trim is found in it; setting `atmosphere/wind-*` instead would be overwritten by the reset.
    """
    fdm["ic/vw-mag-fps"] = math.hypot(north, east) * FT_PER_M
    fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(east, north))  # the direction it blows towards
    rad = math.radians(heading)
    fdm["ic/vn-fps"] = (tas_mps * math.cos(rad) + north) * FT_PER_M
    fdm["ic/ve-fps"] = (tas_mps * math.sin(rad) + east) * FT_PER_M
    fdm["ic/vd-fps"] = 0.0


def _first(x: np.ndarray | float) -> float:
    """The (only) aircraft's value of a float or a 1-element array."""
    return float(np.asarray(x, dtype=float).reshape(-1)[0])


def _wrap(deg: float) -> float:
    """Angle in [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


def _load_fdm(model: str, dt: float) -> jsbsim.FGFDMExec:
    paths = prepare_model(model)
    jsbsim.FGJSBBase().debug_lvl = 0  # before construction: no banner
    fdm = jsbsim.FGFDMExec(str(paths.root_dir), None)
    fdm.set_debug_level(0)
    fdm.set_aircraft_path(str(paths.aircraft_dir))
    fdm.set_engine_path(str(paths.engine_dir))
    fdm.set_systems_path(str(paths.systems_dir))
    with _quiet_stdout():
        loaded = fdm.load_model(model)
    if not loaded:
        raise FlightUQError(f"aircraft.model '{model}': JSBSim could not load {paths.aircraft_dir / model}")
    fdm.disable_output()
    fdm.set_dt(dt)
    return fdm


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence JSBSim's C++ console messages (trim reports, warnings) by pointing fd 1 at /dev/null."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield  # no real stdout (e.g. captured by a notebook): nothing to silence
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        _libc_fflush()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def _libc_fflush() -> None:
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)
