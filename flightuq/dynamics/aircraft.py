"""Aircraft the JSBSim backend supports: stock JSBSim models with flightuq's own autopilot system.

Each name is a model folder of the installed `jsbsim` package with a gains file
`aircraft/systems/flightuq_gains_<name>.xml` in this project. Two classes: a light piston single (c172p)
and a twin-jet airliner (737). JSBSim's constant-speed-propeller twins and singles (c310, c182, pa28) do not
trim with the engines running in JSBSim 1.3, so the jet is the faster class.
"""

from __future__ import annotations

SUPPORTED_AIRCRAFT: tuple[str, ...] = ("c172p", "737")

# The bundled scenario that flies each supported aircraft (its altitude, speed and calibrated turn lag).
BUNDLED_SCENARIO: dict[str, str] = {"c172p": "paper", "737": "paper-737"}

# The kinematic model's turn lag (roll-in before the heading moves) measured against JSBSim with our autopilot
# on each aircraft's bundled scenario by tools/calibrate_turn.py: a scenario that gives none gets this one.
CALIBRATED_TURN_LAG_S: dict[str, float] = {"c172p": 1.1, "737": 2.1}
