"""Controllers by name: the built-in baseline, or a trained run (folder or checkpoint) from `flightuq train`."""

from __future__ import annotations

from pathlib import Path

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

    agent = load_agent(path)
    return lambda obs: agent.act(obs, deterministic=True)
