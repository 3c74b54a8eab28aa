"""Epistemic and aleatoric uncertainty of the critic ensemble (the paper's u_e and u_a) on the training
modules, through autograd where a gradient is wanted:

    u_e(s, a) = Var_i(mu_i(s, a))         variance of the member means (population variance, 1/N)
    u_a(s, a) = mean_i sigma_i(s, a)^2    mean of the member variances

Both come from the same forward pass that gives the members' (mu_i, sigma_i), by `inference.from_members`
(the one formula; inference itself, without gradients, is `agent.inference.PolicyInference`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch

from flightuq.agent.inference import check_chunk_size, from_members
from flightuq.agent.networks import GaussianCriticEnsemble, SquashedGaussianActor
from flightuq.channels import CHANNELS
from flightuq.errors import ConfigError

__all__ = ["ensemble_uncertainty", "from_members", "policy_uncertainty_gradient"]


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


def policy_uncertainty_gradient(
    actor: SquashedGaussianActor,
    critic: GaussianCriticEnsemble,
    obs: np.ndarray,
    channel: str = "epistemic",
    chunk_size: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """u(s) = u_channel(s, pi(s)) and du/ds by autograd through the actor and the critics, for obs
    (B, obs_dim): values (B,) and gradients (B, obs_dim), `chunk_size` rows at a time (`check_chunk_size`)."""
    if channel not in CHANNELS:
        raise ConfigError(f"channel: must be one of {', '.join(CHANNELS)} (got {channel!r})")
    which = CHANNELS.index(channel)
    values, grads = [], []
    with torch.enable_grad():
        for o in _chunks(critic, obs, chunk_size):
            o.requires_grad_(True)
            u = from_members(*critic(o, actor.act(o)))[which]
            (g,) = torch.autograd.grad(u.sum(), o)  # rows are independent: row i's sum term is u_i
            values.append(u.detach().cpu().numpy())
            grads.append(g.cpu().numpy())
    return _joined(values), _joined(grads, critic.obs_dim)


def _chunks(
    critic: GaussianCriticEnsemble, obs: np.ndarray, chunk_size: int | None
) -> Iterator[torch.Tensor]:
    """Rows of obs as tensors of the critic's device and type, `chunk_size` at a time."""
    chunk_size = check_chunk_size(chunk_size)
    p = next(critic.parameters())
    rows = np.asarray(obs).reshape(-1, critic.obs_dim)
    for start in range(0, len(rows), chunk_size):
        yield torch.as_tensor(rows[start : start + chunk_size], dtype=p.dtype, device=p.device)


def _joined(parts: list[np.ndarray], width: int | None = None) -> np.ndarray:
    if parts:
        return np.concatenate(parts)
    return np.zeros((0,) if width is None else (0, width), dtype=np.float32)
