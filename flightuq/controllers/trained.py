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
        batch = np.atleast_2d(obs)
        if hasattr(self.agent, "uncertainty_at"):
            return self.agent.uncertainty_at(batch)
        return self.agent.uncertainty(batch, np.atleast_2d(self.agent.act(batch, deterministic=True)))
