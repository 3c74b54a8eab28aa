"""A trained run's deterministic policy as a controller, with its critics' uncertainty."""

from __future__ import annotations

from typing import Any

import numpy as np

from flightuq.controllers.base import StatelessController


class AgentController(StatelessController):
    """A `TrainedAgent`'s deterministic policy; reports the critics' (u_e, u_a) for any decision."""

    name = "policy"

    def __init__(self, agent: Any) -> None:
        self.agent = agent

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, deterministic=True)

    def uncertainty(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) for env actions `action` at `obs` (batches)."""
        return self.agent.uncertainty(np.atleast_2d(obs), np.atleast_2d(action))

    def uncertainty_at(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) at (s, π(s)) for a batch of observations."""
        return self.agent.uncertainty_at(np.atleast_2d(obs))


def policy_observation(agent: Any) -> list[str] | None:
    """The observation names a trained run's policy takes: as the run recorded them, else those of the
    scenario it trained on; None for a run without a scenario (a plain Gymnasium env)."""
    names = agent.metadata.get("observation_names")
    if names:
        return list(names)
    if agent.scenario is None:
        return None
    from flightuq.run_files import parse_run_scenario
    from flightuq.task.observation import observation_names

    return observation_names(parse_run_scenario(agent.scenario, agent.source.parent))


def check_scenario_fits(agent: Any, scenario: Any, option: str = "--scenario") -> None:
    """ConfigError naming `option` and the scenario unless `scenario`'s observation is the one the policy of
    `agent` (a `TrainedAgent`) takes: the same names in the same order, not just the same size, so that a
    scenario with wind observations fails against a still-air policy even where the sizes agree."""
    from flightuq.errors import ConfigError
    from flightuq.task.observation import observation_names

    names = observation_names(scenario)
    expected = policy_observation(agent)
    if expected is None:
        if len(names) == agent.agent.obs_dim:
            return
        expected_text = f"{agent.agent.obs_dim} values"
    elif names == expected:
        return
    else:
        expected_text = _describe(expected)
    raise ConfigError(
        f"{option} {scenario.name}: observations of {_describe(names)}; the policy of {agent.source.parent} "
        f"takes {expected_text} (fly it on a scenario with the observation it trained on)"
    )


def _describe(names: list[str]) -> str:
    """ "11 values (2 detectors, wind)"."""
    detectors = sum(n.startswith("detector") and n.endswith("_distance") for n in names)
    parts = [f"{detectors} detector{'s' if detectors != 1 else ''}"]
    if any(n.startswith("wind_") for n in names):
        parts.append("wind")
    if zones := sum(n.startswith("weather") and n.endswith("_severity") for n in names):
        parts.append(f"weather radar of {zones} zone{'s' if zones != 1 else ''}")
    return f"{len(names)} values ({', '.join(parts)})"
