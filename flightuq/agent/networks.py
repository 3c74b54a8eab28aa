"""The actor (squashed Gaussian) and the ensemble of N Gaussian critics Z_i(s, a) = N(mu_i, sigma_i^2).

The ensemble keeps each layer's weights of all N members in one stacked tensor (N, in, out) and evaluates
all members with one `torch.baddbmm` per layer. Measured with `python tools/bench_agent.py --loop` on the
2-core Xeon this project targets (1 torch thread, N = 5, 256x256, critic forward + backward on 512 rows):
the batched form ran 1.2-1.7x faster (over several runs) than a Python loop over N `nn.Sequential`
critics (one matmul kernel and one autograd node per layer instead of N), so the loop is not used.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

# Actor log-std range (as SB3/CleanRL): keeps exp(log_std) away from 0 and from huge exploration noise.
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0


def _uniform_init_(t: torch.Tensor, fan_in: int, generator: torch.Generator) -> torch.Tensor:
    """nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), drawn from an explicit generator."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        return t.uniform_(-bound, bound, generator=generator)


# Output widths up to this use the transposed product (W^T x^T)^T: MKL's batched GEMM with a 2-column
# output ran 2.4x slower (203 us against 86 us for the critic's mu/sigma head, N = 5, 512 rows) than
# with those 2 as rows.
_NARROW_OUTPUT = 8


def _affine(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """x @ W + b per member, in float32; x and W float32, or both already in a lower matmul type."""
    if x.dtype != torch.float32:
        return torch.add(torch.bmm(x, weight), bias)  # float32 by type promotion, in one pass
    if weight.shape[2] <= _NARROW_OUTPUT:
        wt = weight.transpose(1, 2).contiguous()
        return torch.baddbmm(bias.transpose(1, 2), wt, x.transpose(1, 2)).transpose(1, 2)
    return torch.baddbmm(bias, x, weight)


def _weight_grad(x: torch.Tensor, grad_out: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """x^T @ grad_out per member, in `dtype`; transposed for narrow outputs, as in `_affine`."""
    if grad_out.shape[2] <= _NARROW_OUTPUT:
        return torch.bmm(grad_out.transpose(1, 2), x).transpose(1, 2).to(dtype).contiguous()
    return torch.bmm(x.transpose(1, 2), grad_out).to(dtype)


class _EnsembleLinear(torch.autograd.Function):
    """y = x @ W + b for every member at once (optionally followed by an in-place ReLU), with the weight and
    bias gradients taken from the first `rows` rows of the batch only.

    The row split lets one forward pass carry the critic-loss batch (s, a) and the actor-loss batch
    (s, pi(s)) together: the actor's gradient flows through the critics into the action without touching
    the critics' parameter gradients (SAC's actor step treats the critics as fixed).

    ReLUs are done in place and their backward by the layer that consumes them: with `input_is_relu`,
    x is a ReLU's output used by this layer alone, and the input gradient this layer returns is already
    the gradient at that ReLU's input, masked in place by (x > 0) on the tensor this layer just made. So
    the producing layer (`relu=True`) neither saves its output a second time nor allocates a masked copy
    of its incoming gradient (these layers are memory-bound on CPU besides the matmuls themselves).

    `input_grad_from = (r, c)` limits the input gradient to rows >= r and columns >= c (zero elsewhere):
    on the first layer only the actor rows' action columns need one, which saves a (N, 2B, in) matmul.
    None: every row and column.

    `matmul_dtype` (e.g. torch.bfloat16) runs the three matmuls with inputs in that type and float32
    accumulation, everything else (bias, ReLU, gradients handed on, parameters) in float32: mixed
    precision for the hidden layers, where nearly all the FLOPs are. None: float32 throughout. (The ReLU
    mask is then read from the bfloat16 copy of x, which rounds only positives below ~1e-40 to 0.)
    """

    @staticmethod
    def forward(
        ctx,
        x: torch.Tensor,
        weight: torch.Tensor,
        bias: torch.Tensor,
        rows: int,
        relu: bool,
        input_is_relu: bool = False,
        input_grad_from: tuple[int, int] | None = None,
        matmul_dtype: torch.dtype | None = None,
    ):
        if matmul_dtype is not None:
            x, weight = x.to(matmul_dtype), weight.to(matmul_dtype)
        y = _affine(x, weight, bias)
        if relu:
            y.relu_()
        ctx.save_for_backward(x, weight)
        ctx.rows, ctx.input_is_relu, ctx.input_grad_from = rows, input_is_relu, input_grad_from
        ctx.matmul_dtype = matmul_dtype
        return y

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        # grad_out is the gradient at this layer's pre-activation: a ReLU on the output was undone by
        # the consumer (class docstring).
        x, weight = ctx.saved_tensors
        rows = ctx.rows
        wide = grad_out.dtype  # the parameters' type (float32; float64 for gradient checks)
        grad_x = grad_w = grad_b = None
        if ctx.needs_input_grad[2]:
            grad_b = grad_out[:, :rows].sum(dim=1, keepdim=True)
        g = grad_out if ctx.matmul_dtype is None else grad_out.to(ctx.matmul_dtype)
        if ctx.needs_input_grad[0]:
            if ctx.input_grad_from is None:
                grad_x = torch.bmm(g, weight.transpose(1, 2))
            else:
                r, c = ctx.input_grad_from
                grad_x = torch.zeros(x.shape, dtype=g.dtype, device=x.device)
                grad_x[:, r:, c:] = torch.bmm(g[:, r:], weight[:, c:].transpose(1, 2))
            if ctx.input_is_relu:
                # In the matmul's type, then widened: masking commutes with widening, and the narrow
                # copy is half the memory traffic.
                torch.ops.aten.threshold_backward.grad_input(grad_x, x, 0.0, grad_input=grad_x)
            grad_x = grad_x.to(wide)
        if ctx.needs_input_grad[1]:
            grad_w = _weight_grad(x[:, :rows], g[:, :rows], wide)
        return grad_x, grad_w, grad_b, None, None, None, None, None


class GaussianCriticEnsemble(nn.Module):
    """N independent MLP critics, each mapping (s, a) to (mu_i, sigma_i) of a Gaussian return Z_i.

    sigma_i = softplus(raw_i) + sigma_min, then capped at sigma_max if given. Parameters are stacked:
    ``weights[k]`` has shape (N, in_k, out_k), ``biases[k]`` (N, 1, out_k).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        ensemble_size: int,
        hidden_sizes: Sequence[int],
        *,
        sigma_min: float,
        sigma_max: float | None,
        generator: torch.Generator,
        hidden_matmul_dtype: torch.dtype | None = None,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim, self.ensemble_size = obs_dim, act_dim, ensemble_size
        # Matmul input type of the hidden-to-hidden layers (None: float32); see `_EnsembleLinear`.
        self.hidden_matmul_dtype = hidden_matmul_dtype
        self.sigma_min = float(sigma_min)
        self.sigma_max = None if sigma_max is None else float(sigma_max)
        sizes = [obs_dim + act_dim, *hidden_sizes, 2]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(sizes):
            self.weights.append(
                nn.Parameter(_uniform_init_(torch.empty(ensemble_size, fan_in, fan_out), fan_in, generator))
            )
            self.biases.append(
                nn.Parameter(_uniform_init_(torch.empty(ensemble_size, 1, fan_out), fan_in, generator))
            )

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, *, weight_grad_rows: int | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member on the batch: returns (mu, sigma), each of shape (N, B).

        With `weight_grad_rows=k` (SAC's fused critic and actor pass, see `_EnsembleLinear`), parameter
        gradients come only from the first k rows and the input gradient only reaches the actions of the
        other rows (observations come from the buffer and need none); the default is an ordinary module.
        """
        x = torch.cat([obs, act], dim=-1).expand(self.ensemble_size, -1, -1)
        return self.forward_members(x, self.weights, self.biases, weight_grad_rows)

    def forward_members(
        self,
        x: torch.Tensor,
        weights: Sequence[torch.Tensor],
        biases: Sequence[torch.Tensor],
        weight_grad_rows: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The ensemble MLP on x (M, B, in) with the given stacked weights of M members (M may be a subset,
        e.g. a random pair of target members)."""
        last = len(weights) - 1
        rows = x.shape[1] if weight_grad_rows is None else weight_grad_rows
        first_input_grad = None if weight_grad_rows is None else (rows, self.obs_dim)
        for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
            dtype = self.hidden_matmul_dtype if 0 < k < last else None
            if torch.is_grad_enabled():
                x = _EnsembleLinear.apply(
                    x, w, b, rows, k < last, k > 0, first_input_grad if k == 0 else None, dtype
                )
            else:  # targets and acting: no autograd bookkeeping
                x = _affine(x, w, b) if dtype is None else _affine(x.to(dtype), w.to(dtype), b)
                if k < last:
                    x.relu_()
        mu = x[..., 0]
        sigma = F.softplus(x[..., 1]) + self.sigma_min
        if self.sigma_max is not None:
            sigma = sigma.clamp(max=self.sigma_max)
        return mu, sigma


class SquashedGaussianActor(nn.Module):
    """pi(a|s): a = tanh(u), u ~ N(m(s), exp(log_std(s))^2); actions live in [-1, 1]^act_dim."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], *, generator: torch.Generator
    ):
        super().__init__()
        sizes = [obs_dim, *hidden_sizes]
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in itertools.pairwise(sizes))
        self.head = nn.Linear(sizes[-1], 2 * act_dim)
        self.act_dim = act_dim
        for layer in [*self.hidden, self.head]:
            _uniform_init_(layer.weight, layer.in_features, generator)
            _uniform_init_(layer.bias, layer.in_features, generator)

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of the pre-tanh Gaussian."""
        x = obs
        for layer in self.hidden:
            x = F.relu(layer(x))
        mean, raw_log_std = self.head(x).split(self.act_dim, dim=-1)
        # tanh rescaling into [LOG_STD_MIN, LOG_STD_MAX] (CleanRL) keeps gradients alive at the bounds.
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(raw_log_std) + 1.0)
        return mean, log_std

    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised sample a = tanh(m + std * noise) and its log-density log pi(a|s), shape (B,)."""
        mean, log_std = self.distribution(obs)
        u = mean + log_std.exp() * noise
        action = torch.tanh(u)
        # log N(u; m, std) - sum log(1 - tanh(u)^2), the latter as 2(log 2 - u - softplus(-2u)) (stable).
        log_prob = (-0.5 * noise.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        log_prob = log_prob - (2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))).sum(-1)
        return action, log_prob

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """The deterministic action tanh(m(s))."""
        return torch.tanh(self.distribution(obs)[0])
