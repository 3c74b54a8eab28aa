"""Epistemic and aleatoric uncertainty of the critic ensemble (the paper's u_e and u_a).

    u_e(s, a) = Var_i(mu_i(s, a))         variance of the member means (population variance, 1/N)
    u_a(s, a) = mean_i sigma_i(s, a)^2    mean of the member variances

Both come from the same forward pass that gives the members' (mu_i, sigma_i).
"""

from __future__ import annotations

import numpy as np
import torch

from flightuq.agent.networks import GaussianCriticEnsemble


def from_members(mu: torch.Tensor, sigma: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(u_e, u_a), each of shape (B,), from member outputs mu, sigma of shape (N, B)."""
    return mu.var(dim=0, correction=0), sigma.square().mean(dim=0)


@torch.no_grad()
def ensemble_uncertainty(
    critic: GaussianCriticEnsemble, obs: torch.Tensor | np.ndarray, act: torch.Tensor | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """u_e and u_a for any batch of (s, a): obs (B, obs_dim), act (B, act_dim) in the agent's [-1, 1]
    action space. Returns two float numpy arrays of shape (B,)."""
    device = next(critic.parameters()).device
    obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device).reshape(-1, critic.obs_dim)
    act_t = torch.as_tensor(np.asarray(act, dtype=np.float32), device=device).reshape(-1, critic.act_dim)
    u_e, u_a = from_members(*critic(obs_t, act_t))
    return u_e.cpu().numpy(), u_a.cpu().numpy()
