"""A trained agent's actor and critic ensemble evaluated in numpy: inference without importing torch.

Importing torch costs ~1 s, the larger part of a short `evaluate` or `fly --controller RUN`; acting and
scoring a decision need only the forward passes of `agent.networks`, written here again in numpy with the
same operations in the same precision:

    actor      x -> relu(x W_l^T + b_l) for each hidden layer, then (mean, raw log-std) = x W^T + b;
               the deterministic action is tanh(mean)
    critic     per member i: x = [s, a], relu layers, then (mu_i, raw sigma_i);
               sigma_i = softplus(raw) + sigma_min (clamped at sigma_max)
    u_e = Var_i(mu_i) (population variance), u_a = mean_i sigma_i^2       (`agent.uncertainty`)

A run whose critic hidden layers multiply in bfloat16 (`matmul_precision`) is evaluated so too: the inputs
of those matmuls are rounded to bfloat16 (round to nearest even), the products summed in float32 and the
result rounded to bfloat16 before the bias, as torch's bfloat16 `bmm` does. Results agree with the torch
networks to float32 summation order (tests/test_agent_deploy.py checks actions to 1e-5 and u_e, u_a to
1e-3 relative); training, gradients and the deployment monitor stay on torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# Rows per forward in `uncertainty_at`: each critic layer then holds N x 4096 x width float32 (21 MB at N = 5,
# width 256).
CHUNK_ROWS = 4096
# torch's softplus returns x itself above this (beta = 1).
_SOFTPLUS_LINEAR_ABOVE = 20.0


def to_bfloat16(x: np.ndarray) -> np.ndarray:
    """float32 values rounded to the nearest bfloat16 (ties to even), still as float32 (finite inputs).
    In place on a float32 array of its own (`x` itself is returned), else on a copy."""
    x = np.require(x, dtype=np.float32, requirements=("C", "W"))
    bits = x.view(np.uint32)
    carry = bits >> np.uint32(16)
    carry &= np.uint32(1)
    carry += np.uint32(0x7FFF)
    bits += carry
    bits &= np.uint32(0xFFFF0000)
    return x


def softplus(x: np.ndarray) -> np.ndarray:
    """log(1 + e^x) as torch computes it (x itself above 20)."""
    return np.where(
        x > _SOFTPLUS_LINEAR_ABOVE, x, np.log1p(np.exp(np.minimum(x, _SOFTPLUS_LINEAR_ABOVE)))
    ).astype(np.float32)


class NumpyNetworks:
    """The inference half of an `EnsembleSAC` from its `state_tensors` as numpy arrays: `act` (deterministic
    only) and `uncertainty` in the agent's [-1, 1] action space, `uncertainty_at` at (s, pi(s))."""

    def __init__(self, tensors: dict[str, np.ndarray], agent_config: Any, obs_dim: int, act_dim: int) -> None:
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.actor_hidden = [
            (_f32(tensors[f"actor.hidden.{i}.weight"]).T.copy(), _f32(tensors[f"actor.hidden.{i}.bias"]))
            for i in range(_count(tensors, "actor.hidden.", ".weight"))
        ]
        self.actor_head = (_f32(tensors["actor.head.weight"]).T.copy(), _f32(tensors["actor.head.bias"]))
        layers = _count(tensors, "critic.weights.", "")
        weights = [_f32(tensors[f"critic.weights.{k}"]) for k in range(layers)]
        biases = [_f32(tensors[f"critic.biases.{k}"]) for k in range(layers)]
        self.bfloat16 = agent_config.matmul_precision == "bfloat16"
        # The hidden-to-hidden weights as the matmul sees them (rounded once, not every call); the biases
        # as rows (N, out).
        self.critic_layers = [
            (to_bfloat16(w) if self.bfloat16 and 0 < k < layers - 1 else w, b[:, 0])
            for k, (w, b) in enumerate(zip(weights, biases, strict=True))
        ]
        self.sigma_min = float(agent_config.sigma_min)
        self.sigma_max = None if agent_config.sigma_max is None else float(agent_config.sigma_max)

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Deterministic actions tanh(mean(s)) in [-1, 1]^act_dim for obs (B, obs_dim)."""
        if not deterministic:
            raise ValueError(
                "numpy inference acts deterministically only (sampling needs the agent's generator)"
            )
        x = _f32(obs).reshape(-1, self.obs_dim)
        for w, b in self.actor_hidden:
            x = np.maximum(x @ w + b, 0.0)
        w, b = self.actor_head
        return np.tanh((x @ w + b)[:, : self.act_dim])

    def members(self, obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mu, sigma) of every member, each (N, B); one member at a time (2-D matmuls, which numpy hands to
        BLAS; its broadcast 3-D matmul ran several times slower)."""
        x0 = np.concatenate(
            [_f32(obs).reshape(-1, self.obs_dim), _f32(act).reshape(-1, self.act_dim)], axis=1
        )
        (w_first, b_first), *hidden, (w_last, b_last) = self.critic_layers
        out = np.empty((len(w_first), len(x0), 2), np.float32)
        for i in range(len(w_first)):
            x = x0 @ w_first[i]
            x += b_first[i]
            for w, b in hidden:
                np.maximum(x, 0.0, out=x)
                x = to_bfloat16(to_bfloat16(x) @ w[i]) if self.bfloat16 else x @ w[i]
                x += b[i]
            np.maximum(x, 0.0, out=x)
            np.matmul(x, w_last[i], out=out[i])
            out[i] += b_last[i]
        sigma = softplus(out[..., 1]) + np.float32(self.sigma_min)
        if self.sigma_max is not None:
            sigma = np.minimum(sigma, np.float32(self.sigma_max))
        return out[..., 0], sigma

    def uncertainty(self, obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a), each (B,), of the critic ensemble at (s, a), a in the agent's action space."""
        mu, sigma = self.members(obs, act)
        return mu.var(axis=0), np.square(sigma).mean(axis=0)

    def uncertainty_at(self, obs: np.ndarray, chunk_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) at (s, pi(s)) for obs (B, obs_dim), `chunk_size` rows at a time (None: CHUNK_ROWS)."""
        chunk_size = CHUNK_ROWS if chunk_size is None else chunk_size
        rows = _f32(obs).reshape(-1, self.obs_dim)
        u_e, u_a = np.empty(len(rows), np.float32), np.empty(len(rows), np.float32)
        for start in range(0, len(rows), chunk_size):
            chunk = rows[start : start + chunk_size]
            u_e[start : start + len(chunk)], u_a[start : start + len(chunk)] = self.uncertainty(
                chunk, self.act(chunk)
            )
        return u_e, u_a


def _f32(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)


def _count(tensors: dict[str, Any], prefix: str, suffix: str) -> int:
    """How many consecutive layers `prefix<i><suffix>` there are."""
    n = 0
    while f"{prefix}{n}{suffix}" in tensors:
        n += 1
    return n
