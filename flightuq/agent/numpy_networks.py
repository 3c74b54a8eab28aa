"""The numpy backend of `agent.inference.PolicyInference`: inference without importing torch.

Importing torch costs ~1 s, the larger part of a short `evaluate` or `fly --controller RUN`; acting and
scoring a decision need only the matmul layers, which numpy hands to BLAS.

A run whose critic hidden layers multiply in bfloat16 (`matmul_precision`) is evaluated so too: the inputs
of those matmuls are rounded to bfloat16 (round to nearest even), the products summed in float32 and the
result rounded to bfloat16 before the bias, as torch's bfloat16 matmul does (it sums in float32 too, in
its own order, so the two agree to float32 summation order, not to the bit).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the weights' type only: inference imports this backend
    from flightuq.agent.inference import NetworkWeights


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


class NumpyNetworks:
    """`agent.inference.Backend` on numpy, float32; each critic member on its own 2-D matmuls (numpy's
    broadcast 3-D matmul ran several times slower)."""

    name = "numpy"
    dtype = np.dtype(np.float32)

    def __init__(self, weights: NetworkWeights, bfloat16: bool) -> None:
        self.bfloat16 = bfloat16
        self.obs_dim, self.act_dim = weights.obs_dim, weights.act_dim
        self.actor_layers = [(_f32(w).T.copy(), _f32(b)) for w, b in weights.actor]
        self.actor_head = (_f32(weights.head[0]).T.copy(), _f32(weights.head[1]))
        (w_first, b_first), *hidden, (w_last, b_last) = [(_f32(w), _f32(b)) for w, b in weights.critic]
        # Per member: the weights as the matmul sees them (the hidden ones rounded once, not every call),
        # the biases as rows; the last layer transposed, (2, in), so that (mu, raw sigma) come out as rows.
        self.members = [
            (
                (w_first[k], b_first[k, 0]),
                [(to_bfloat16(w[k].copy()) if bfloat16 else w[k], b[k, 0]) for w, b in hidden],
                (w_last[k].T.copy(), b_last[k, 0][:, None]),
            )
            for k in range(weights.ensemble_size)
        ]

    def policy(self, obs: np.ndarray) -> np.ndarray:
        # Allocating forms: on the one row of a decision they ran ~5 % faster than in-place ones.
        x = obs
        for w, b in self.actor_layers:
            x = np.maximum(x @ w + b, _ZERO)
        w, b = self.actor_head
        return np.tanh(x @ w + b)

    def heads(self, obs: np.ndarray, act: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        act = self.policy(obs) if act is None else act
        x0 = np.concatenate([obs, act], axis=1)
        out = np.empty((len(self.members), 2, len(x0)), np.float32)
        for i, ((w_first, b_first), hidden, (w_last, b_last)) in enumerate(self.members):
            x = x0 @ w_first
            x += b_first
            for w, b in hidden:
                np.maximum(x, _ZERO, out=x)
                x = to_bfloat16(to_bfloat16(x) @ w) if self.bfloat16 else x @ w
                x += b
            np.maximum(x, _ZERO, out=x)
            np.matmul(w_last, x.T, out=out[i])
            out[i] += b_last
        return act, out


_ZERO = np.float32(0.0)


def _f32(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float32)
