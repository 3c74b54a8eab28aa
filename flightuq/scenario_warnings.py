"""What a valid scenario allows but probably does not mean, printed by `flightuq scenario check`.

Apart from `flightuq.scenario` because one warning reads the kinematic turbulence calibration
(`flightuq.dynamics.turbulence`), which itself reads scenarios.
"""

from __future__ import annotations

import math

from flightuq.dynamics.turbulence import calibration_conditions
from flightuq.geodesy import inverse
from flightuq.scenario import Scenario, degrees_ahead_of_goal


def scenario_warnings(scenario: Scenario) -> list[str]:
    """What is allowed but probably not meant (printed by `scenario check`): a start box that reaches the goal
    line, a detector that covers the start box, and kinematic turbulence far from the conditions it was
    calibrated at."""
    out = []
    if min(degrees_ahead_of_goal(scenario.start, scenario.goal)) <= 0.0:
        out.append(
            "part of the start box lies on or past the goal line: episodes started there succeed at once"
        )
    corners = [(lat, lon) for lat in scenario.start.lat_deg for lon in scenario.start.lon_deg]
    for j, d in enumerate(scenario.detectors):
        nearest = min(inverse(lat, lon, d.lat_deg, d.lon_deg)[0] for lat, lon in corners)
        if nearest < d.range_m:
            p_d = math.exp(-((nearest / d.range_m) ** 2))
            out.append(
                f"detectors[{j}] is {nearest / 1e3:.1f} km from the start box, inside its range_m: p_d up to "
                f"{p_d:.0%} at the first decision"
            )
    if scenario.turbulence.severity or scenario.turbulence_zones:
        calibrated = calibration_conditions(scenario.aircraft.model) or {}
        here = {
            "altitude_m": scenario.aircraft.altitude_m,
            "airspeed_mps": scenario.aircraft.airspeed_mps,
            "decision_interval_s": scenario.timing.decision_interval_s,
        }
        off = [
            f"{k} {here[k]:g} (calibrated at {calibrated[k]:g})"
            for k in here
            if k in calibrated and abs(here[k] - calibrated[k]) > 0.1 * abs(calibrated[k])
        ]
        if off:
            out.append(
                "the kinematic model's turbulence was calibrated at other conditions: "
                + ", ".join(off)
                + "; recalibrate with tools/calibrate_turbulence.py for numbers that hold here"
            )
    return out
