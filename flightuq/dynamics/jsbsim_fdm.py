"""JSBSim backend: one stock JSBSim aircraft flown by flightuq's autopilot (`aircraft/systems/`).

Each decision sets the autopilot's target heading to the current heading plus the commanded change and runs
the FDM for one decision interval at the scenario's FDM rate. The autopilot (bank-to-turn heading hold,
altitude hold, airspeed hold) and the failure guards run inside JSBSim at FDM rate; Python only sets
targets, runs frames and reads the state, so a decision costs about as much as the bare `fdm.run()` loop.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import jsbsim
import numpy as np

from flightuq.dynamics.jsbsim_overlay import check_model, prepare_model
from flightuq.dynamics.state import AircraftState
from flightuq.errors import FlightUQError
from flightuq.scenario import Scenario, load_scenario

FT_PER_M = 1.0 / 0.3048
KT_PER_MPS = 3600.0 / 1852.0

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

    # ----------------------------------------------------------------------------------------------
    # Dynamics protocol

    def reset(
        self, lat_deg: np.ndarray, lon_deg: np.ndarray, heading_deg: np.ndarray, seed: int | None = None
    ) -> AircraftState:
        """Trimmed straight and level flight at the scenario's altitude and true airspeed."""
        fdm, ac = self.fdm, self.scenario.aircraft
        lat, lon, heading = (float(np.asarray(v).reshape(-1)[0]) for v in (lat_deg, lon_deg, heading_deg))
        fdm["flightuq/ap/engage"] = 0
        if seed is not None:
            fdm["simulation/randomseed"] = int(seed) % (2**31 - 1)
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
        self._clear_peaks()
        state = self._read_state()
        if state.failure is not None and state.failure[0] is not None:
            raise TrimError(f"aircraft.model '{ac.model}': JSBSim trim gave a non-finite state")
        self._last_finite = state
        return state

    def step(self, heading_change_deg: np.ndarray) -> AircraftState:
        """Target heading = current heading + change; fly one decision interval (shorter on a failure).

        A non-finite change holds the current heading. `peaks` then holds the interval's largest hold errors.
        """
        fdm = self.fdm
        change = float(np.asarray(heading_change_deg, dtype=float).reshape(-1)[0])
        current = fdm["attitude/psi-deg"]
        self.target_heading_deg = _wrap(current + change if math.isfinite(change) else current)
        fdm["flightuq/ap/heading-target-deg"] = self.target_heading_deg
        self._clear_peaks()
        remaining = self.frames_per_decision
        while remaining > 0:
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
                *(np.array(getattr(self._last_finite, f)) for f in _FIELDS), failure=[NONFINITE_REASON]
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
        )
        if not all(math.isfinite(v) for v in values):
            reason: str | None = NONFINITE_REASON
        else:
            reason = GUARD_REASONS.get(int(fdm["flightuq/guard/code"]))
        lat, lon, psi, alt, tas, phi = values
        return AircraftState(
            np.array([lat]),
            np.array([_wrap(lon)]),
            np.array([_wrap(psi)]),
            np.array([alt]),
            np.array([tas]),
            np.array([phi]),
            failure=[reason],
        )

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


_FIELDS = ("lat_deg", "lon_deg", "heading_deg", "altitude_m", "airspeed_mps", "bank_deg")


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
