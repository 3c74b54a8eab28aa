"""The torch backend of `agent.inference.PolicyInference`: an `EnsembleSAC`'s matmul layers with the agent's
operations in the agent's precision (the actor in float32, the critics' hidden matmuls in the chosen
`hidden_matmul_dtype`), arranged for inference on the CPU:

- each critic member runs on its own (rows, width) slice, so its activations stay in cache between layers
  (the ensemble-wide (N, rows, width) tensors do not);
- every intermediate goes into a buffer allocated once per row count: fresh tensors of this size page-fault
  on every allocation (an allocating ReLU ran 8x slower than an in-place one);
- a bfloat16 product is widened into float32 before the bias is added (the mixed-type add was half the
  module forward's time in a profile); the same values (float32 addition either way);
- the first layer's bias is a row of its weight against a column of ones;
- the narrow last layer as W^T x^T, so each member's (mu, raw sigma) come out as two rows;
- from `ONEDNN_MIN_ROWS` rows the square float32 hidden layers (width x width, ~90 % of the arithmetic) run
  on oneDNN with weights packed once (`torch.ops.mkldnn._linear_pointwise`, the kernel torch's own compiler
  emits for CPU linears) instead of addmm's MKL: on an AMD EPYC (Zen 4) here oneDNN's float32 kernel ran
  2.2x MKL's at 256 rows and 1.5x at 32, and lost below ~16 rows to its call overhead
  (`python tools/bench_kernels.py` prints both on the machine at hand). Values agree to float32 rounding
  (a different summation order), as between any two differently shaped products.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

if TYPE_CHECKING:  # the weights' type only: inference imports this backend
    from flightuq.agent.inference import NetworkWeights


# Row counts whose buffers are kept (a field uses one or two, the monitor a few); more are dropped first.
_KEPT_SHAPES = 8
# Rows from which the square float32 hidden layers run on oneDNN (module docstring); a decision's one row
# stays on addmm.
ONEDNN_MIN_ROWS = 32
# oneDNN packs a weight for a typical row count; the packed weight serves any count (measured 16-8448).
_PACK_ROWS_HINT = 1024


def onednn_linear_available() -> bool:
    """Whether this torch build has oneDNN and its fused linear op (CPU builds on x86 and ARM do)."""
    try:
        return bool(torch.backends.mkldnn.is_available()) and hasattr(torch.ops.mkldnn, "_linear_pointwise")
    except (AttributeError, RuntimeError):
        return False


def packed_linear(w_in_out: torch.Tensor) -> torch.Tensor | None:
    """A float32 (in, out) weight packed for oneDNN's linear (which wants (out, in)); None where oneDNN
    is unavailable or the weight is not float32 on the CPU."""
    if w_in_out.dtype != torch.float32 or w_in_out.device.type != "cpu" or not onednn_linear_available():
        return None
    return torch.ops.mkldnn._reorder_linear_weight(w_in_out.t().contiguous(), _PACK_ROWS_HINT)


def module_tensors(sac: Any) -> dict[str, torch.Tensor]:
    """The actor's and the online critic's tensors of an `EnsembleSAC`, named as in its `state_tensors`
    (detached views of the parameters, not copies)."""
    return {
        f"{prefix}.{name}": t.detach()
        for prefix, module in (("actor", sac.actor), ("critic", sac.critic))
        for name, t in module.state_dict().items()
    }


class TorchNetworks:
    """`agent.inference.Backend` on torch, on the weights' device and in their float type."""

    name = "torch"

    def __init__(self, weights: NetworkWeights, hidden_matmul_dtype: torch.dtype | None) -> None:
        first_w, first_b = weights.critic[0]
        self.device, self.torch_dtype = first_w.device, first_w.dtype
        self.dtype = np.dtype(str(self.torch_dtype).removeprefix("torch."))
        self.bfloat16 = hidden_matmul_dtype == torch.bfloat16
        self.obs_dim, self.act_dim = weights.obs_dim, weights.act_dim
        self.actor_layers = [(w.t(), b) for w, b in weights.actor]
        self.actor_head = (weights.head[0].t(), weights.head[1])
        dtype = hidden_matmul_dtype
        last_w, last_b = weights.critic[-1]
        self.members = [
            (
                torch.cat([first_w[k], first_b[k]]).contiguous(),
                [
                    (w[k].contiguous() if dtype is None else w[k].to(dtype), b[k, 0], dtype)
                    for w, b in weights.critic[1:-1]
                ],
                (last_w[k].t().contiguous(), last_b[k, 0][:, None]),
            )
            for k in range(weights.ensemble_size)
        ]
        self._work: dict[int, dict[str, Any]] = {}
        self.onednn_min_rows: float = ONEDNN_MIN_ROWS  # math.inf: addmm at every row count (benchmarks)
        self._pack()

    def _pack(self) -> None:
        """oneDNN copies of the square float32 layers (None where not square, not float32 or no oneDNN):
        the actor's, and each critic member's hidden ones."""
        self.actor_packed = [_square_packed(w) for w, _ in self.actor_layers]
        self.critic_packed = [
            [_square_packed(w) if dtype is None else None for w, _, dtype in hidden]
            for _, hidden, _ in self.members
        ]

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the packed weights (oneDNN's opaque tensors have no storage to pickle) and the
        work buffers; both are rebuilt on load."""
        state = self.__dict__.copy()
        for name in ("actor_packed", "critic_packed"):
            state.pop(name)
        state["_work"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._pack()

    def policy(self, obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            o = self._tensor(obs)
            ws = self._buffers(len(o))
            self._actor(o, ws)
            return ws["x0"][:, self.obs_dim : -1].cpu().numpy().copy()

    def heads(self, obs: np.ndarray, act: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode():
            o = self._tensor(obs)
            ws = self._buffers(len(o))
            if act is None:
                self._actor(o, ws)
            else:
                ws["x0"][:, self.obs_dim : -1] = self._tensor(act)
            x0, out = ws["x0"], ws["out"]
            x0[:, : self.obs_dim] = o
            onednn = len(o) >= self.onednn_min_rows
            for k, ((first, hidden, (w_last, b_last)), packed) in enumerate(
                zip(self.members, self.critic_packed, strict=True)
            ):
                x = torch.mm(x0, first, out=ws["act"][0])
                for i, ((w, b, dtype), w_packed) in enumerate(zip(hidden, packed, strict=True), start=1):
                    x.relu_()
                    if onednn and w_packed is not None:
                        x = _linear(x, w_packed, b)
                    elif dtype is None:
                        x = torch.addmm(b, x, w, out=ws["act"][i])
                    else:
                        product = torch.mm(ws["narrow"][i].copy_(x), w, out=ws["product"][i])
                        x = ws["act"][i].copy_(product).add_(b)
                torch.addmm(b_last, w_last, x.relu_().t(), out=out[k])
            return x0[:, self.obs_dim : -1].cpu().numpy(), out.cpu().numpy()

    def _actor(self, obs: torch.Tensor, ws: dict[str, Any]) -> None:
        """The deterministic action into x0's action columns."""
        x, onednn = obs, len(obs) >= self.onednn_min_rows
        for (w, b), w_packed, out in zip(self.actor_layers, self.actor_packed, ws["actor"], strict=True):
            x = _linear(x, w_packed, b) if onednn and w_packed is not None else torch.addmm(b, x, w, out=out)
            x = x.relu_()
        head = torch.addmm(self.actor_head[1], x, self.actor_head[0], out=ws["head"])
        torch.tanh(head, out=ws["x0"][:, self.obs_dim : -1])

    def _tensor(self, rows: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(rows)).to(self.device)

    def _buffers(self, rows: int) -> dict[str, Any]:
        if rows not in self._work:
            if len(self._work) >= _KEPT_SHAPES:
                self._work.pop(next(iter(self._work)))

            def buf(cols: int, dtype: Any = None) -> torch.Tensor:
                return torch.empty(rows, cols, dtype=dtype or self.torch_dtype, device=self.device)

            first, hidden, _ = self.members[0]
            x0 = buf(self.obs_dim + self.act_dim + 1)
            x0[:, -1] = 1.0
            self._work[rows] = {
                "x0": x0,
                "actor": [buf(w.shape[1]) for w, _ in self.actor_layers],
                "head": buf(self.act_dim),
                "act": [buf(first.shape[1])] + [buf(w.shape[1]) for w, _, _ in hidden],
                "narrow": [None] + [None if d is None else buf(w.shape[0], d) for w, _, d in hidden],
                "product": [None] + [None if d is None else buf(w.shape[1], d) for w, _, d in hidden],
                "out": torch.empty(len(self.members), 2, rows, dtype=self.torch_dtype, device=self.device),
            }
        return self._work[rows]


def _square_packed(w_in_out: torch.Tensor) -> torch.Tensor | None:
    """`packed_linear` of a square layer (the ones worth it), else None."""
    return packed_linear(w_in_out) if w_in_out.shape[0] == w_in_out.shape[1] else None


def _linear(x: torch.Tensor, w_packed: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """x W^T + b on oneDNN (a fresh tensor: the op allocates its output)."""
    return torch.ops.mkldnn._linear_pointwise(x, w_packed, b, "none", [None], "")
