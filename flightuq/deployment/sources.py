"""The trained agent as the monitor's uncertainty source and as confident-action's candidate scorer.

`AgentSource(agent)(obs)` gives (u_e, u_a) at (s, pi(s)) through `flightuq.agent.inference.UncertaintyKernel` (the
actor and the critics with the same operations, per member, in cache-friendly order): on one row it costs
~0.55x the networks' module forward, on the 32 rows of descend-uncertainty ~0.8x (tools/bench_monitor.py).
Where the networks are not that kernel's layout it falls back to the module forward
(`agent.inference.policy_uncertainty_source` makes that choice for every caller).

The critics run with float32 matmuls: the bfloat16 hidden layers that `auto` picks for training batches
cost ~2-5x more than float32 on a single row on this CPU, and deployment scores one row at a time. They run
on a float32 view of the agent's critic (the same weights), so the agent itself is left as it was loaded.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch

from flightuq.agent.losses import gaussian_cvar
from flightuq.agent.uncertainty import from_members


class AgentSource:
    """obs (n, size) -> (u_e, u_a) at (s, pi(s)) for a `TrainedAgent`; `candidates` for given env actions."""

    def __init__(self, agent: Any) -> None:
        self.agent = agent
        # A shallow copy shares the parameters; only its matmul type differs (float32: module docstring).
        self.critic = copy.copy(agent.agent.critic)
        self.critic.hidden_matmul_dtype = None
        self.cvar_alpha = float(agent.config.agent.cvar_alpha)
        from flightuq.agent.inference import policy_uncertainty_source

        self._kernel, _ = policy_uncertainty_source(agent.agent, critic=self.critic)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._kernel(np.asarray(obs, dtype=np.float32).reshape(-1, self.critic.obs_dim))

    @torch.no_grad()
    def candidates(
        self, obs: np.ndarray, env_actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(risk value, u_e, u_a) at each (s, a): risk = mean over members of CVaR_alpha(Z_i), the actor's
        objective with the run's alpha."""
        o = torch.from_numpy(np.asarray(obs, dtype=np.float32).reshape(-1, self.critic.obs_dim))
        a = torch.from_numpy(np.asarray(self.agent.to_agent_action(env_actions), dtype=np.float32))
        mu, sigma = self.critic(o, a.reshape(len(o), -1))
        u_e, u_a = from_members(mu, sigma)
        return gaussian_cvar(mu, sigma, self.cvar_alpha).mean(dim=0).numpy(), u_e.numpy(), u_a.numpy()
