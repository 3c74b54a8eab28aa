"""Controllers by name: the built-in baseline, or a trained run (folder or checkpoint) from `flightuq train`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flightuq.baseline import BaselineController
from flightuq.errors import ConfigError
from flightuq.rollout import Controller
from flightuq.scenario import Scenario


def load_controller(spec: str, scenario: Scenario) -> Controller:
    """ "baseline", or the path of a training run folder or checkpoint (its policy, deterministic)."""
    if spec == "baseline":
        return BaselineController(scenario)
    path = Path(spec)
    if not path.exists():
        raise ConfigError(f"--controller {spec}: not 'baseline' and no such run folder or checkpoint")
    from flightuq.agent import load_agent  # torch is imported only when an agent is used

    return AgentController(load_agent(path))


class AgentController:
    """A trained agent's deterministic policy; also reports its critics' (u_e, u_a) for any decision."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, deterministic=True)

    def uncertainty(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.agent.uncertainty(np.atleast_2d(obs), np.atleast_2d(action))
