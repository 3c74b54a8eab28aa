"""Deployment: fly a trained policy only while it is confident (the paper's "Uses for uncertainty in
deployment").

- `normalisation`: raw u -> score (z, Gamma CDF, min-max); `normalisation_file`: RUN/normalisation.json.
- `monitored`: `monitored_controller`, a policy, its uncertainty source and a contingency behind one monitor.
- `monitor`: the hysteresis state machine (no torch); `switching`: `SwitchingController`, the `Controller`.
- `contingencies`: descend-uncertainty, confident-action, baseline, hold-heading, and `register_contingency`.
- `batched`: `fly_monitored_batch` / `fly_alone_batch`, the monitor over a vector env's aircraft;
  `batch_monitor`: `BatchMonitor`; `random_switching`: the `RandomSwitching` control and `switching_rates`.
- `sources`: the trained agent as uncertainty source (torch: import `flightuq.deployment.sources` itself).
"""

from flightuq.deployment.batch_monitor import BatchMonitor
from flightuq.deployment.batched import Arm, fly_alone_batch, fly_arm, fly_monitored_batch
from flightuq.deployment.contingencies import (
    CONTINGENCIES,
    ConfidentAction,
    ContingencyContext,
    DescendUncertainty,
    make_contingency,
    register_contingency,
)
from flightuq.deployment.monitor import DEFAULT_THRESHOLD, Monitor, Verdict, check_thresholds
from flightuq.deployment.monitored import monitored_controller
from flightuq.deployment.normalisation import (
    METHODS,
    ChannelScale,
    Normaliser,
    buffer_stats,
    conformal_threshold,
    field_range,
)
from flightuq.deployment.normalisation_file import NormalisationFile, heading_averaged_field
from flightuq.deployment.position import Locator
from flightuq.deployment.random_switching import RandomSwitching, SwitchingRates, switching_rates
from flightuq.deployment.switching import SwitchingController

__all__ = [
    "CONTINGENCIES",
    "DEFAULT_THRESHOLD",
    "METHODS",
    "Arm",
    "BatchMonitor",
    "ChannelScale",
    "ConfidentAction",
    "ContingencyContext",
    "DescendUncertainty",
    "Locator",
    "Monitor",
    "NormalisationFile",
    "Normaliser",
    "RandomSwitching",
    "SwitchingController",
    "SwitchingRates",
    "Verdict",
    "buffer_stats",
    "check_thresholds",
    "conformal_threshold",
    "field_range",
    "fly_alone_batch",
    "fly_arm",
    "fly_monitored_batch",
    "heading_averaged_field",
    "make_contingency",
    "monitored_controller",
    "register_contingency",
    "switching_rates",
]
