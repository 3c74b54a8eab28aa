"""The trained agent as the monitor's uncertainty source and as confident-action's candidate scorer.

`AgentSource(agent)(obs)` gives (u_e, u_a) at (s, pi(s)), `candidates` the risk and (u_e, u_a) at given
actions, `policy_and_uncertainty` the policy's env action with (u_e, u_a) at it (a batch of aircraft in one
forward): all through one `agent.inference.PolicyInference` on torch.

The critics run with float32 matmuls: the bfloat16 hidden layers that `auto` picks for training batches
cost ~2-5x more than float32 on a single row on this CPU, and deployment scores one row at a time. The
inference object is built from the agent's weights with its own matmul type, so the agent itself is left as
it was loaded.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flightuq.agent.inference import PolicyInference
from flightuq.agent.spaces import to_env_action


class AgentSource:
    """obs (n, size) -> (u_e, u_a) at (s, pi(s)) for a `TrainedAgent`; `candidates` for given env actions."""

    def __init__(self, agent: Any) -> None:
        from flightuq.agent.losses import cvar_coefficient

        self.agent = agent
        self.inference = PolicyInference.of_sac(agent.agent, float32_critics=True)
        self.cvar_alpha = float(agent.config.agent.cvar_alpha)
        self._cvar_coefficient = cvar_coefficient(self.cvar_alpha)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inference.uncertainty_at(obs)

    def candidates(
        self, obs: np.ndarray, env_actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(risk value, u_e, u_a) at each (s, a): risk = mean over members of CVaR_alpha(Z_i), the actor's
        objective with the run's alpha."""
        return self.inference.candidates(obs, self.agent.to_agent_action(env_actions), self._cvar_coefficient)

    def policy_and_uncertainty(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(the policy's deterministic env actions (n, act_dim), u_e (n,), u_a (n,)) at (s, pi(s))."""
        action, u_e, u_a = self.inference.policy_and_uncertainty(obs)
        return to_env_action(action, self.agent.action_low, self.agent.action_high), u_e, u_a
