"""A fused inference path for (u_e, u_a) at (s, pi(s)): what fields and the deployment monitor evaluate on
many states or every decision, with the agent's arithmetic reordered for speed on the CPU."""

from __future__ import annotations

from typing import Any

import numpy as np

# Rows per forward in `UncertaintyKernel`: one member's (rows, 256) float32 activations (1 MB) stay in a
# core's L2 between the layers; 1024 ran fastest of 256..4096 (tools/bench_field.py --chunk).
KERNEL_ROWS = 1024


class UncertaintyKernel:
    """(u_e, u_a) at (s, pi(s)) for obs (B, obs_dim) as `agent.uncertainty.policy_uncertainty` computes
    them, with the same operations in the same precision (the actor in float32, the critics' hidden
    matmuls in the agent's `hidden_matmul_dtype`), reordered for inference on the CPU:

    - each member runs on its own (rows, width) slice, so its activations stay in cache between layers
      (the ensemble-wide (N, rows, width) tensors do not);
    - every intermediate goes into a buffer allocated once: fresh tensors of this size page-fault on
      every allocation (an allocating ReLU ran 8x slower than an in-place one);
    - the bfloat16 product is widened into float32 before the bias is added (the mixed-type add was half
      the agent path's time in a profile); bit-identical (float32 addition either way);
    - the first layer's bias is a row of the weight against a column of ones;
    - Var_i(mu_i) as mean((mu - mean mu)^2), the means as sums of rows (`torch.var` over N rows costs ~25
      ns an element).

    `tests/test_fields.py` checks it against `policy_uncertainty` to float32 rounding (u_a comes out bit for
    bit, u_e within ~3e-7 relative: the variance's summation order).
    """

    def __init__(self, actor: Any, critic: Any, chunk_size: int = KERNEL_ROWS) -> None:
        import torch

        weights = [w.detach() for w in critic.weights]
        biases = [b.detach() for b in critic.biases]
        dtype = critic.hidden_matmul_dtype
        self.chunk_size = chunk_size
        self.obs_dim, self.act_dim = critic.obs_dim, critic.act_dim
        self.sigma_min, self.sigma_max = critic.sigma_min, critic.sigma_max
        self.device, self.dtype = weights[0].device, weights[0].dtype
        self.actor_layers = [(lin.weight.detach().t(), lin.bias.detach()) for lin in actor.hidden]
        self.actor_head = (actor.head.weight.detach().t(), actor.head.bias.detach())
        self.members = [
            (
                torch.cat([weights[0][k], biases[0][k]]).contiguous(),
                [
                    (w[k].contiguous() if dtype is None else w[k].to(dtype), b[k, 0], dtype)
                    for w, b in zip(weights[1:-1], biases[1:-1], strict=True)
                ],
                (weights[-1][k].t().contiguous(), biases[-1][k, 0][:, None]),
            )
            for k in range(critic.ensemble_size)
        ]
        self._work: dict[int, dict[str, Any]] = {}

    @classmethod
    def of(cls, sac: Any, chunk_size: int = KERNEL_ROWS, critic: Any = None) -> UncertaintyKernel | None:
        """The kernel for an `EnsembleSAC` (with `critic` in place of its own, e.g. a float32 view of it), or
        None when its networks are not the layout this knows."""
        try:
            critic, actor = sac.critic if critic is None else critic, sac.actor
            # >= 1 hidden layer each, and the critic's output is (mu, raw sigma) (`GaussianCriticEnsemble`)
            known = len(critic.weights) >= 2 and critic.weights[-1].shape[2] == 2 and len(actor.hidden) >= 1
            return cls(actor, critic, chunk_size) if known else None
        except (AttributeError, TypeError, IndexError):
            return None

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        import torch

        rows = np.ascontiguousarray(obs, dtype=np.float32).reshape(-1, self.obs_dim)
        u_e, u_a = np.empty(len(rows), np.float32), np.empty(len(rows), np.float32)
        with torch.inference_mode():
            for start in range(0, len(rows), self.chunk_size):
                o = torch.from_numpy(rows[start : start + self.chunk_size]).to(self.device)
                e, a = self.forward(o)
                u_e[start : start + len(o)] = e.cpu().numpy()
                u_a[start : start + len(o)] = a.cpu().numpy()
        return u_e, u_a

    def forward(self, obs: Any) -> tuple[Any, Any]:
        """(u_e, u_a) tensors for an obs tensor (B, obs_dim); call under `torch.inference_mode()`."""
        import torch
        from torch.nn import functional as F

        ws = self._buffers(obs.shape[0])
        x = obs
        for (w, b), out in zip(self.actor_layers, ws["actor"], strict=True):
            x = torch.addmm(b, x, w, out=out).relu_()
        head = torch.addmm(self.actor_head[1], x, self.actor_head[0], out=ws["head"])
        x0 = ws["x0"]
        x0[:, : self.obs_dim] = obs
        torch.tanh(head[:, : self.act_dim], out=x0[:, self.obs_dim : -1])  # the deterministic action
        out = ws["out"]
        for k, (first, hidden, (w_last, b_last)) in enumerate(self.members):
            x = torch.mm(x0, first, out=ws["act"][0])
            for i, (w, b, dtype) in enumerate(hidden, start=1):
                x.relu_()
                if dtype is None:
                    x = torch.addmm(b, x, w, out=ws["act"][i])
                else:
                    product = torch.mm(ws["narrow"][i].copy_(x), w, out=ws["product"][i])
                    x = ws["act"][i].copy_(product).add_(b)
            torch.addmm(b_last, w_last, x.relu_().t(), out=out[k])
        sigma = F.softplus(out[:, 1]) + self.sigma_min
        if self.sigma_max is not None:
            sigma = sigma.clamp(max=self.sigma_max)
        mu = out[:, 0]
        # from_members' population variance in two passes, the means as sums of the N rows: torch's var,
        # sum and mean over the N rows (dim 0) cost 5-25 ns an element here
        return _row_mean((mu - _row_mean(mu)).square_()), _row_mean(sigma.square_())

    def _buffers(self, rows: int) -> dict[str, Any]:
        if rows not in self._work:
            import torch

            def buf(cols: int, dtype: Any = None) -> Any:
                return torch.empty(rows, cols, dtype=dtype or self.dtype, device=self.device)

            first, hidden, _ = self.members[0]
            x0 = buf(self.obs_dim + self.act_dim + 1)
            x0[:, -1] = 1.0
            self._work[rows] = {
                "x0": x0,
                "actor": [buf(w.shape[1]) for w, _ in self.actor_layers],
                "head": buf(self.actor_head[0].shape[1]),
                "act": [buf(first.shape[1])] + [buf(w.shape[1]) for w, _, _ in hidden],
                "narrow": [None] + [None if d is None else buf(w.shape[0], d) for w, _, d in hidden],
                "product": [None] + [None if d is None else buf(w.shape[1], d) for w, _, d in hidden],
                "out": torch.empty(len(self.members), 2, rows, dtype=self.dtype, device=self.device),
            }
        return self._work[rows]


def _row_mean(x: Any) -> Any:
    """x.mean(dim=0) for a few rows, as a sum of rows."""
    total = x[0].clone()
    for row in x[1:]:
        total += row
    return total.div_(x.shape[0])


def policy_uncertainty_source(sac: Any, critic: Any = None) -> tuple[Any, str]:
    """(obs -> (u_e, u_a) at (s, pi(s)), its name) for an `EnsembleSAC` (with `critic` in place of its own):
    the fused kernel where its networks are the layout it knows, else the module forward
    (`agent.uncertainty.policy_uncertainty`). The one place that choice is made."""
    kernel = UncertaintyKernel.of(sac, critic=critic)
    if kernel is not None:
        return kernel, "ensemble-kernel"
    from flightuq.agent.uncertainty import policy_uncertainty

    actor, critic = sac.actor, sac.critic if critic is None else critic
    return (lambda obs: policy_uncertainty(actor, critic, obs)), "policy_uncertainty"
