"""`load_controller(spec, scenario)`: the one way commands get a controller."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from flightuq.controllers.base import Controller, HoldHeading
from flightuq.controllers.baseline import BaselineController
from flightuq.errors import ConfigError
from flightuq.scenario import Scenario

# Built-in controllers by name; anything else is a training run folder or checkpoint.
BUILT_IN: dict[str, Callable[[Scenario], Controller]] = {
    "baseline": BaselineController,
    "hold-heading": lambda scenario: HoldHeading(),
}


def load_controller(spec: str, scenario: Scenario, *, option: str = "--controller") -> Controller:
    """A built-in controller by name, or the policy of a training run folder / checkpoint."""
    if spec in BUILT_IN:
        return BUILT_IN[spec](scenario)
    path = Path(spec)
    if not path.exists():
        raise ConfigError(
            f"{option} {spec}: not one of {', '.join(BUILT_IN)} and no such run folder or checkpoint"
        )
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController, check_scenario_fits

    agent = load_agent(path, inference="numpy")  # a controller only acts and scores: no torch import
    check_scenario_fits(agent, scenario)
    return AgentController(agent)
