"""One inference path for a trained agent: its deterministic action and the critics' (u_e, u_a).

    actor      x -> relu(x W_l^T + b_l) for each hidden layer, then mean = x W^T + b (the head's first
               act_dim outputs); the deterministic action is tanh(mean)
    critic     per member i: x = [s, a], relu layers, then (mu_i, raw sigma_i);
               sigma_i = softplus(raw sigma_i) + sigma_min, capped at sigma_max
    u_e = Var_i(mu_i) (population variance, 1/N),  u_a = mean_i sigma_i^2

`PolicyInference` holds the weights once, checked against that layout (`network_weights`), and runs the
matmul layers on a backend: torch (`agent.torch_networks`, for a live `EnsembleSAC`: fields, the monitor,
the trainer's snapshots) or numpy (`agent.numpy_networks`, for commands that must not import torch). The
backend returns the members' raw outputs; sigma, u_e, u_a and the CVaR risk are computed here, in numpy,
once for both. Rows go through `chunk_size` at a time (`check_chunk_size`: one rule for every backend).

A run whose critic hidden layers multiply in bfloat16 (`matmul_precision`) is evaluated so by both backends
(numpy emulates the rounding); the deployment monitor asks for float32 critics instead (`float32_critics`).
Training keeps its own autograd layer (`agent.networks`); this module imports neither torch nor scipy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from flightuq.errors import ConfigError

# Rows per backend call unless a caller gives its own (`check_chunk_size`), by backend. torch: one member's
# (1024, 256) float32 activations (1 MB) stay in a core's L2 between the layers, 1024 ran fastest of 256..4096
# (tools/bench_field.py --chunk). numpy: OpenBLAS splits a product over its threads, and on (1024, 256) rows
# its threads spent 1.8x the CPU time of 4096 rows (the same with one thread).
CHUNK_ROWS = {"torch": 1024, "numpy": 4096}
# torch's softplus returns x itself above this (beta = 1).
_SOFTPLUS_LINEAR_ABOVE = 20.0


def check_chunk_size(chunk_size: Any, backend: str = "torch") -> int:
    """`chunk_size` as rows per forward (None: the backend's CHUNK_ROWS); ConfigError unless an integer >= 1."""
    if chunk_size is None:
        return CHUNK_ROWS[backend]
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int | np.integer) or chunk_size < 1:
        raise ConfigError(f"chunk_size {chunk_size!r}: must be an integer >= 1 (rows per forward)")
    return int(chunk_size)


def from_members(mu: Any, sigma: Any) -> tuple[Any, Any]:
    """(u_e, u_a), each (B,), from member outputs mu, sigma (N, B): the population variance of the means
    and the mean of the variances. numpy arrays or torch tensors (autograd flows through)."""
    n = mu.shape[0]  # means as sums over the members: numpy's mean costs ~3 us more per call on a few rows
    centred = mu - mu.sum(0) / n
    return (centred * centred).sum(0) / n, (sigma * sigma).sum(0) / n


def softplus(x: np.ndarray) -> np.ndarray:
    """log(1 + e^x) as torch computes it (x itself above 20), in x's float type."""
    return np.where(x > _SOFTPLUS_LINEAR_ABOVE, x, np.log1p(np.exp(np.minimum(x, _SOFTPLUS_LINEAR_ABOVE))))


@dataclass(frozen=True)
class NetworkWeights:
    """The inference half of an `EnsembleSAC` in the layout this module knows, as arrays of one kind (numpy
    or torch): actor layers (W (out, in), b (out,)) with >= 1 hidden layer, the head's mean rows, and critic
    layers (W (N, in, out), b (N, 1, out)) with >= 1 hidden layer and 2 outputs (mu, raw sigma)."""

    obs_dim: int
    act_dim: int
    actor: list[tuple[Any, Any]]
    head: tuple[Any, Any]
    critic: list[tuple[Any, Any]]

    @property
    def ensemble_size(self) -> int:
        return int(self.critic[0][0].shape[0])


def network_weights(tensors: Mapping[str, Any], obs_dim: int, act_dim: int) -> NetworkWeights:
    """The actor's and the critic's tensors of a `state_tensors` mapping (other entries, e.g. the target
    critic, are not read), checked against the layout of `NetworkWeights`: ConfigError naming the tensor for
    anything else (a missing or unknown tensor, shapes that do not chain, a critic without 2 outputs)."""

    def shape(name: str) -> tuple[int, ...]:
        if name not in tensors:
            raise ConfigError(
                f"network layout: no tensor {name} (an actor and critic ensemble of EnsembleSAC)"
            )
        return tuple(int(n) for n in tensors[name].shape)

    def expect(name: str, got: tuple[int, ...], want: tuple[int, ...]) -> None:
        if got != want:
            raise ConfigError(f"network layout: {name} has shape {got}, expected {want}")

    used: set[str] = set()
    actor, width = [], obs_dim
    while f"actor.hidden.{len(actor)}.weight" in tensors:
        name = f"actor.hidden.{len(actor)}"
        out = shape(f"{name}.weight")[0]
        expect(f"{name}.weight", shape(f"{name}.weight"), (out, width))
        expect(f"{name}.bias", shape(f"{name}.bias"), (out,))
        actor.append((tensors[f"{name}.weight"], tensors[f"{name}.bias"]))
        used |= {f"{name}.weight", f"{name}.bias"}
        width = out
    expect("actor.head.weight", shape("actor.head.weight"), (2 * act_dim, width))
    expect("actor.head.bias", shape("actor.head.bias"), (2 * act_dim,))
    head = (tensors["actor.head.weight"][:act_dim], tensors["actor.head.bias"][:act_dim])
    used |= {"actor.head.weight", "actor.head.bias"}

    critic, width = [], obs_dim + act_dim
    members = shape("critic.weights.0")[0]
    while f"critic.weights.{len(critic)}" in tensors:
        k = len(critic)
        out = shape(f"critic.weights.{k}")[2]
        expect(f"critic.weights.{k}", shape(f"critic.weights.{k}"), (members, width, out))
        expect(f"critic.biases.{k}", shape(f"critic.biases.{k}"), (members, 1, out))
        critic.append((tensors[f"critic.weights.{k}"], tensors[f"critic.biases.{k}"]))
        used |= {f"critic.weights.{k}", f"critic.biases.{k}"}
        width = out
    if width != 2:
        raise ConfigError(
            f"network layout: the critic's last layer has {width} outputs, expected 2 (mu, raw sigma)"
        )
    if not actor or len(critic) < 2:
        raise ConfigError("network layout: the actor and the critics need >= 1 hidden layer each")
    unknown = sorted(k for k in tensors if k.split(".")[0] in ("actor", "critic") and k not in used)
    if unknown:
        raise ConfigError(f"network layout: unknown tensor {unknown[0]} (not an EnsembleSAC actor or critic)")
    return NetworkWeights(obs_dim, act_dim, actor, head, critic)


class Backend(Protocol):
    """The matmul layers of `NetworkWeights` on one array library. Inputs are rows (B, obs_dim) and
    (B, act_dim) in `dtype`, B <= the caller's chunk; `policy` returns an array of its own, `heads` numpy
    views valid until the next call."""

    name: str
    dtype: np.dtype
    bfloat16: bool

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """tanh(mean(s)), (B, act_dim)."""
        ...

    def heads(self, obs: np.ndarray, act: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(the actions the critics were evaluated at, each member's (mu, raw sigma) as (N, 2, B)) at
        `act`, or at the policy's deterministic action where `act` is None (actor, then critics)."""
        ...


class PolicyInference:
    """A trained agent's deterministic policy and its critics' (u_e, u_a), in the agent's [-1, 1] action
    space, on a torch or numpy backend (module docstring). `chunk_size` (None: the backend's CHUNK_ROWS)
    bounds the rows per forward of every method; a method's own `chunk_size` overrides it for that call."""

    def __init__(
        self,
        backend: Backend,
        weights: NetworkWeights,
        sigma_min: float,
        sigma_max: float | None,
        chunk_size: Any = None,
    ) -> None:
        self.backend = backend
        self.obs_dim, self.act_dim = weights.obs_dim, weights.act_dim
        self.ensemble_size = weights.ensemble_size
        self.sigma_min = float(sigma_min)
        self.sigma_max = None if sigma_max is None else float(sigma_max)
        self.chunk_size = check_chunk_size(chunk_size, backend.name)

    @classmethod
    def from_tensors(
        cls,
        tensors: Mapping[str, np.ndarray],
        obs_dim: int,
        act_dim: int,
        agent_config: Any,
        chunk_size: Any = None,
    ) -> PolicyInference:
        """On numpy, from a model file's `state_tensors` read as numpy arrays (no torch import), with the
        run's `AgentConfig` (sigma range, matmul precision)."""
        from flightuq.agent.numpy_networks import NumpyNetworks

        weights = network_weights(tensors, obs_dim, act_dim)
        backend = NumpyNetworks(weights, bfloat16=agent_config.matmul_precision == "bfloat16")
        return cls(backend, weights, agent_config.sigma_min, agent_config.sigma_max, chunk_size)

    @classmethod
    def of_sac(cls, sac: Any, *, float32_critics: bool = False, chunk_size: Any = None) -> PolicyInference:
        """On torch, from an `EnsembleSAC`'s networks as they are now (on their device, in their type),
        the critics' hidden matmuls in the critic's `hidden_matmul_dtype` unless `float32_critics`."""
        from flightuq.agent.torch_networks import TorchNetworks, module_tensors

        weights = network_weights(module_tensors(sac), sac.obs_dim, sac.act_dim)
        dtype = None if float32_critics else sac.critic.hidden_matmul_dtype
        backend = TorchNetworks(weights, hidden_matmul_dtype=dtype)
        return cls(backend, weights, sac.critic.sigma_min, sac.critic.sigma_max, chunk_size)

    @property
    def name(self) -> str:
        """The backend's name ("torch", "numpy")."""
        return self.backend.name

    def act(self, obs: np.ndarray, deterministic: bool = True, chunk_size: Any = None) -> np.ndarray:
        """Deterministic actions tanh(mean(s)) in [-1, 1]^act_dim, (B, act_dim) for obs (B, obs_dim)."""
        if not deterministic:
            raise ValueError("inference acts deterministically only (sampling needs the agent's generator)")
        rows = self._rows(obs, self.obs_dim)
        step = self._step(chunk_size)
        if 0 < len(rows) <= step:  # one chunk: a decision
            return self.backend.policy(rows)
        out = np.empty((len(rows), self.act_dim), self.backend.dtype)
        for start, stop in self._chunks(len(rows), step):
            out[start:stop] = self.backend.policy(rows[start:stop])
        return out

    def policy_and_uncertainty(
        self, obs: np.ndarray, chunk_size: Any = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(deterministic action (B, act_dim), u_e (B,), u_a (B,)) at (s, pi(s)) for obs (B, obs_dim): the
        actor and the critics in one forward per chunk."""
        action, u_e, u_a, _ = self._evaluate(obs, None, chunk_size, want_action=True)
        return action, u_e, u_a

    def uncertainty_at(self, obs: np.ndarray, chunk_size: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a), each (B,), at (s, pi(s)) for obs (B, obs_dim)."""
        _, u_e, u_a, _ = self._evaluate(obs, None, chunk_size)
        return u_e, u_a

    def uncertainty(
        self, obs: np.ndarray, act: np.ndarray, chunk_size: Any = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a), each (B,), at (s, a) for obs (B, obs_dim) and agent actions a (B, act_dim)."""
        _, u_e, u_a, _ = self._evaluate(obs, act, chunk_size)
        return u_e, u_a

    def candidates(
        self, obs: np.ndarray, act: np.ndarray, cvar_coefficient: float, chunk_size: Any = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(risk, u_e, u_a) at (s, a), agent actions: risk = mean_i CVaR_alpha(Z_i) = mean_i (mu_i - c sigma_i)
        with c = `losses.cvar_coefficient(alpha)` (the actor's objective)."""
        _, u_e, u_a, risk = self._evaluate(obs, act, chunk_size, cvar_coefficient=cvar_coefficient)
        return risk, u_e, u_a

    def _evaluate(
        self,
        obs: np.ndarray,
        act: np.ndarray | None,
        chunk_size: Any,
        want_action: bool = False,
        cvar_coefficient: float | None = None,
    ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray | None]:
        rows = self._rows(obs, self.obs_dim)
        acts = None if act is None else self._rows(act, self.act_dim)
        if acts is not None and len(acts) != len(rows):
            raise ValueError(f"{len(rows)} observations but {len(acts)} actions")
        n, step = len(rows), self._step(chunk_size)
        if 0 < n <= step:  # one chunk (a decision, a fleet): no output buffers to fill
            taken, u_e, u_a, risk = self._chunk(rows, acts, cvar_coefficient)
            return (taken.copy() if want_action else None), u_e, u_a, risk
        dtype = self.backend.dtype
        u_e, u_a = np.empty(n, dtype), np.empty(n, dtype)
        action = np.empty((n, self.act_dim), dtype) if want_action else None
        risk = None if cvar_coefficient is None else np.empty(n, dtype)
        for start, stop in self._chunks(n, step):
            part = self._chunk(rows[start:stop], None if acts is None else acts[start:stop], cvar_coefficient)
            u_e[start:stop], u_a[start:stop] = part[1], part[2]
            if action is not None:
                action[start:stop] = part[0]
            if risk is not None:
                risk[start:stop] = part[3]
        return action, u_e, u_a, risk

    def _chunk(
        self, rows: np.ndarray, acts: np.ndarray | None, cvar_coefficient: float | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """One backend call: (the actions the critics saw, a view into the backend's buffers; u_e; u_a;
        mean_i (mu_i - c sigma_i) with c = `cvar_coefficient`, or None)."""
        taken, raw = self.backend.heads(rows, acts)
        mu, sigma = raw[:, 0], self._sigma(raw[:, 1])
        u_e, u_a = from_members(mu, sigma)
        if cvar_coefficient is None:
            return taken, u_e, u_a, None
        return taken, u_e, u_a, (mu - mu.dtype.type(cvar_coefficient) * sigma).sum(0) / len(mu)

    def _sigma(self, raw: np.ndarray) -> np.ndarray:
        sigma = softplus(raw)
        sigma += sigma.dtype.type(self.sigma_min)
        if self.sigma_max is not None:
            np.minimum(sigma, sigma.dtype.type(self.sigma_max), out=sigma)
        return sigma

    def _rows(self, x: np.ndarray, width: int) -> np.ndarray:
        return np.asarray(x, dtype=self.backend.dtype).reshape(-1, width)

    def _step(self, chunk_size: Any) -> int:
        """Rows per backend call: `chunk_size` (checked) or this object's."""
        return self.chunk_size if chunk_size is None else check_chunk_size(chunk_size)

    @staticmethod
    def _chunks(n: int, step: int) -> list[tuple[int, int]]:
        return [(start, min(start + step, n)) for start in range(0, n, step)]


def policy_uncertainty_source(sac: Any) -> tuple[Any, str]:
    """(obs -> (u_e, u_a) at (s, pi(s)), the backend's name) for an `EnsembleSAC` as its networks are now:
    what the trainer's field snapshots evaluate."""
    inference = PolicyInference.of_sac(sac)
    return inference.uncertainty_at, inference.name
