"""The kinematic model's turbulence: what one decision in turbulence does to the aircraft, as calibrated on JSBSim.

Per MIL-F-8785C level, `tools/calibrate_turbulence.py` flies JSBSim's Dryden turbulence with our autopilot and
measures, against the kinematic prediction from the same start, the spread of the heading at the decision's
end, of the position along and across the track (in the frame of the heading at the decision's start), the
mean along-track shortfall (the autopilot loses airspeed in strong gusts), and how often the aircraft upsets
(a JSBSim guard failure) per decision. It writes `turbulence_response.json` beside this file; the model here
draws Gaussian disturbances with those spreads and that mean, and an upset with that probability, from the
env's own uniform draws. Decisions are drawn independently (JSBSim's turbulence is
correlated over ~L/V ≈ 10 s; docs/weather.md gives the correlation the calibration measured).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.errors import ScenarioError
from flightuq.scenario import MAX_SEVERITY_LEVEL, Scenario

RESPONSE_FILE = "turbulence_response.json"
UPSET_REASON = "turbulence-upset"


@dataclass(frozen=True)
class TurbulenceResponse:
    """Arrays indexed by level 0..7 (level 0 is calm: all zero)."""

    sd_heading_deg: np.ndarray
    sd_along_m: np.ndarray
    sd_cross_m: np.ndarray
    upset_per_decision: np.ndarray
    bias_along_m: np.ndarray  # mean along-track residual over calm air's (the model's own)

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> TurbulenceResponse:
        model = scenario.aircraft.model
        table = _calibration().get(model)
        if table is None:
            raise ScenarioError(
                f"{scenario.source}: key 'turbulence': the kinematic model has no turbulence calibration for "
                f"aircraft.model '{model}' (calibrated: {', '.join(sorted(_calibration()))}); "
                "run tools/calibrate_turbulence.py"
            )
        columns = {name: np.zeros(MAX_SEVERITY_LEVEL + 1) for name in (*_COLUMNS, "bias_along_m")}
        calm_along = table["calm"]["mean_along_m"]
        for level, row in table["levels"].items():
            for name in _COLUMNS:
                columns[name][int(level)] = row[name]
            columns["bias_along_m"][int(level)] = row["mean_along_m"] - calm_along
        return cls(**columns)

    def disturbance(self, level: Any, draws: Any) -> tuple[Any, Any, Any, Any]:
        """(heading deg, along m, cross m, upset) for one decision at `level` from four U(0,1) draws
        (shape (n, 4) with `level` (n,), or a list of 4 floats with an int level)."""
        from scipy.special import ndtri  # only scenarios with turbulence pay for scipy

        if isinstance(draws, np.ndarray):
            u = draws
            z = ndtri(u[:, :3])
            return (
                self.sd_heading_deg[level] * z[:, 0],
                self.bias_along_m[level] + self.sd_along_m[level] * z[:, 1],
                self.sd_cross_m[level] * z[:, 2],
                u[:, 3] < self.upset_per_decision[level],
            )
        z = ndtri(np.asarray(draws[:3], dtype=np.float64))
        return (
            float(self.sd_heading_deg[level] * z[0]),
            float(self.bias_along_m[level] + self.sd_along_m[level] * z[1]),
            float(self.sd_cross_m[level] * z[2]),
            bool(draws[3] < self.upset_per_decision[level]),
        )


def calibration_conditions(model: str) -> dict[str, float] | None:
    """The altitude, airspeed and decision interval `model`'s table was measured at (None: not calibrated)."""
    table = _calibration().get(model)
    return None if table is None else dict(table["conditions"])


_COLUMNS = ("sd_heading_deg", "sd_along_m", "sd_cross_m", "upset_per_decision")


@functools.cache
def _calibration() -> dict[str, Any]:
    path = Path(__file__).with_name(RESPONSE_FILE)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ScenarioError(f"{path}: cannot read the turbulence calibration ({e})") from None
