"""The agent: Soft Actor-Critic with an ensemble of Gaussian distributional critics (see `sac`).

The names below load on first use, so that importing a torch-free submodule (`config`, `runaway`) — as the
command line does at start-up — does not import torch (~1 s).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "AgentConfig": "flightuq.agent.config",
    "TrainConfig": "flightuq.agent.config",
    "TrainedAgent": "flightuq.agent.trained",
    "load_agent": "flightuq.agent.trained",
    "ensemble_uncertainty": "flightuq.agent.uncertainty",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'flightuq.agent' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
