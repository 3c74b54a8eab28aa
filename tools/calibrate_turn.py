"""Calibrate the kinematic model's turn lag against JSBSim: prints the best `turn_lag_s` per aircraft.

For each supported aircraft (its bundled scenario), JSBSim with flightuq's autopilot flies a random sequence of
heading commands in [-20, 20] deg. Every decision is then predicted by the kinematic model from JSBSim's own
state at the start of that decision, for each candidate lag; the lag with the smallest mean position error at
the end of the decision wins. The kinematic turn rate itself is fixed by physics (g·tan(bank_limit)/V), so the
lag is the one free parameter: it stands for the roll-in, and for the slower end of the turn as the autopilot
rolls out.

    python tools/calibrate_turn.py [--decisions 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from flightuq.dynamics.aircraft import BUNDLED_SCENARIO, SUPPORTED_AIRCRAFT
from flightuq.dynamics.jsbsim_fdm import JSBSimDynamics
from flightuq.dynamics.kinematic import KinematicModel
from flightuq.dynamics.state import AircraftState
from flightuq.geodesy import inverse, wrap_deg
from flightuq.scenario import Scenario, load_scenario

LAGS = np.round(np.arange(0.0, 8.01, 0.1), 2)


def fly_jsbsim(scenario: Scenario, decisions: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start states (n, 3: lat, lon, heading), commanded changes (n,), end states (n, 3)."""
    rng = np.random.default_rng(seed)
    dyn = JSBSimDynamics(scenario)
    s = dyn.reset(0.0, 0.0, float(rng.uniform(-180.0, 180.0)), seed=seed)
    changes = rng.uniform(-20.0, 20.0, decisions)
    changes[rng.random(decisions) < 0.3] = rng.choice([-20.0, 20.0])  # plenty of full-size commands
    starts, ends = [], []
    for c in changes:
        starts.append([s.lat_deg[0], s.lon_deg[0], s.heading_deg[0]])
        s = dyn.step(np.array([c]))
        if s.failure[0] is not None:
            raise RuntimeError(f"{scenario.aircraft.model}: JSBSim flight failed ({s.failure[0]})")
        ends.append([s.lat_deg[0], s.lon_deg[0], s.heading_deg[0]])
    return np.array(starts), changes, np.array(ends)


def prediction_errors(
    scenario: Scenario, lag_s: float, starts: np.ndarray, changes: np.ndarray, ends: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Kinematic one-decision prediction errors from JSBSim's start states: position (m), heading (deg)."""
    tuned = dataclasses.replace(
        scenario,
        kinematic=dataclasses.replace(scenario.kinematic, turn_lag_s=lag_s, turn_model="coordinated"),
    )
    model = KinematicModel(tuned)
    n = len(changes)
    start = AircraftState(
        starts[:, 0].copy(),
        starts[:, 1].copy(),
        starts[:, 2].copy(),
        np.full(n, scenario.aircraft.altitude_m),
        np.full(n, scenario.aircraft.airspeed_mps),
        np.zeros(n),
    )
    pred = model.propagate(start, changes.copy())
    dist, _ = inverse(pred.lat_deg, pred.lon_deg, ends[:, 0].copy(), ends[:, 1].copy())
    return dist, np.abs(wrap_deg(pred.heading_deg - ends[:, 2]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(
        f"{'aircraft':>8} {'best lag s':>10} {'mean pos err m':>14} {'p95 m':>7} {'err at 0 s':>10} "
        f"{'heading err deg':>15} {'dist/decision m':>15}"
    )
    for model in SUPPORTED_AIRCRAFT:
        scenario = load_scenario(BUNDLED_SCENARIO[model])
        starts, changes, ends = fly_jsbsim(scenario, args.decisions, args.seed)
        errors = {lag: prediction_errors(scenario, float(lag), starts, changes, ends) for lag in LAGS}
        best = min(LAGS, key=lambda lag: errors[lag][0].mean())
        pos, hdg = errors[best]
        flown = scenario.aircraft.airspeed_mps * scenario.timing.decision_interval_s
        print(
            f"{model:>8} {best:10.1f} {pos.mean():14.1f} {np.percentile(pos, 95):7.1f} "
            f"{errors[LAGS[0]][0].mean():10.1f} {hdg.mean():15.2f} {flown:15.0f}"
        )


if __name__ == "__main__":
    main()
