"""Epistemic and aleatoric uncertainty of the critic ensemble (the paper's u_e and u_a).

    u_e(s, a) = Var_i(mu_i(s, a))         variance of the member means (population variance, 1/N)
    u_a(s, a) = mean_i sigma_i(s, a)^2    mean of the member variances

Both come from the same forward pass that gives the members' (mu_i, sigma_i).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch

from flightuq.agent.networks import GaussianCriticEnsemble, SquashedGaussianActor
from flightuq.channels import CHANNELS
from flightuq.errors import ConfigError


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


# Rows per forward: each critic layer then holds N x 16384 x width floats (84 MB at N = 5, width 256).
CHUNK_SIZE = 16_384


def policy_uncertainty(
    actor: SquashedGaussianActor,
    critic: GaussianCriticEnsemble,
    obs: np.ndarray,
    chunk_size: int = CHUNK_SIZE,
) -> tuple[np.ndarray, np.ndarray]:
    """(u_e, u_a) at (s, pi(s)), pi the deterministic action, for obs (B, obs_dim): one actor and one
    ensemble forward per chunk of `chunk_size` rows. Two numpy arrays of shape (B,)."""
    out_e, out_a = [], []
    with torch.no_grad():
        for o in _chunks(critic, obs, chunk_size):
            u_e, u_a = from_members(*critic(o, actor.act(o)))
            out_e.append(u_e.cpu().numpy())
            out_a.append(u_a.cpu().numpy())
    return _joined(out_e), _joined(out_a)


def policy_uncertainty_gradient(
    actor: SquashedGaussianActor,
    critic: GaussianCriticEnsemble,
    obs: np.ndarray,
    channel: str = "epistemic",
    chunk_size: int = CHUNK_SIZE,
) -> tuple[np.ndarray, np.ndarray]:
    """u(s) = u_channel(s, pi(s)) and du/ds by autograd through the actor and the critics, for obs
    (B, obs_dim): values (B,) and gradients (B, obs_dim), chunked as `policy_uncertainty`."""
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


def _chunks(critic: GaussianCriticEnsemble, obs: np.ndarray, chunk_size: int) -> Iterator[torch.Tensor]:
    """Rows of obs as tensors of the critic's device and type, `chunk_size` at a time."""
    if chunk_size < 1:
        raise ConfigError(f"chunk_size: must be >= 1 (got {chunk_size})")
    p = next(critic.parameters())
    rows = np.asarray(obs).reshape(-1, critic.obs_dim)
    for start in range(0, len(rows), chunk_size):
        yield torch.as_tensor(rows[start : start + chunk_size], dtype=p.dtype, device=p.device)


def _joined(parts: list[np.ndarray], width: int | None = None) -> np.ndarray:
    if parts:
        return np.concatenate(parts)
    return np.zeros((0,) if width is None else (0, width), dtype=np.float32)
