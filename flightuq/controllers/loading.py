"""`load_controller(spec, scenario)`: the one way commands get a controller."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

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
    from flightuq.controllers.agent import AgentController, check_scenario_fits

    agent = load_run_agent(spec, option=option)
    check_scenario_fits(agent, scenario)
    return AgentController(agent)


def load_run_agent(spec: str, *, option: str = "--controller") -> Any:
    """The `TrainedAgent` of a training run folder or of a checkpoint file (.safetensors) in one, for
    acting and scoring (numpy: no torch import)."""
    path = Path(spec)
    if not path.exists():
        raise ConfigError(
            f"{option} {spec}: not one of {', '.join(BUILT_IN)} and no such run folder or checkpoint"
        )
    if path.is_file() and path.suffix != ".safetensors":
        raise ConfigError(
            f"{option} {spec}: is a file but not a checkpoint; allowed: {', '.join(BUILT_IN)}, a run folder "
            "or a checkpoint (.safetensors) in one"
        )
    from flightuq.agent.trained import load_agent

    try:
        return load_agent(path, inference="numpy")
    except ConfigError as e:
        raise ConfigError(f"{option} {e}") from None
