"""flightuq: a JSBSim-backed flight-control sandbox for uncertainty-aware reinforcement learning.

Importing the package registers the Gymnasium ids:
- `flightuq/HeadingKinematic-v0` — the heading task on the fast kinematic model (also natively vectorised);
- `flightuq/HeadingJSBSim-v0` — the same task contract on JSBSim flight dynamics.
"""

from __future__ import annotations

from flightuq.registration import register_envs

__version__ = "0.1.0"

register_envs()
