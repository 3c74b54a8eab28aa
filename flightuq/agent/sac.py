"""Soft Actor-Critic with an ensemble of N Gaussian distributional critics (one `update` per gradient step).

One gradient step, in the order of the code below (B = batch, N = critics, alpha = entropy coefficient):

 1. a' ~ pi(.|s') for the target, a~ ~ pi(.|s) for the actor loss (reparameterised, one noise draw).
 2. One batched forward of all N online critics on [(s, a); (s, a~)] -> (mu_i, sigma_i) for both halves.
 3. u_e = Var_i mu_i(s, a), u_a = mean_i sigma_i(s, a)^2 from that same pass (detached).
 4. Shaped reward r~ = r + lambda_e(t) u_e - lambda_a u_a.
 5. Target members on (s', a') -> (mu', sigma') by the target rule (losses.next_state_return);
    y_mean = r~ + gamma (1 - terminated)(mu' - alpha log pi(a'|s')); y_sample: z' = mu' + sigma' xi for mu',
    xi ~ N(0, 1) (clamped to +-target_noise_clip if set).
 6. Critic loss: DSAC-T (losses.dsac_critic_loss, mean term mse or Huber) or Gaussian NLL, on the (s, a) half.
    Actor loss:  mean_B [ alpha log pi(a~|s) - mean_i CVaR_cvar_alpha(Z_i(s, a~)) ] on the (s, a~) half; the
                 critic weights only receive gradient from the first half (networks._EnsembleLinear),
                 so both losses share one forward and one backward pass.
    Entropy:     J(log alpha) = -mean_B [ log alpha (log pi(a~|s) + target_entropy) ] (SAC's autotuning).
 7. One Adam step over all parameters, then Polyak: theta_targ <- (1 - tau) theta_targ + tau theta.

Truncation is not termination: `terminated` zeroes the bootstrap, a time-limit truncation does not.
The noise generator draws, per update: the 2B action noises, the random pair (pair_min), the B xi.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch

from flightuq.agent import losses
from flightuq.agent.config import AgentConfig
from flightuq.agent.networks import GaussianCriticEnsemble, SquashedGaussianActor
from flightuq.agent.uncertainty import ensemble_uncertainty, from_members

# Names of the per-update statistics, in the order `update` returns them.
UPDATE_STATS = (
    "critic_loss",
    "actor_loss",
    "entropy_loss",
    "entropy_coef",
    "u_e",
    "u_a",
    "q_mean",
    "sigma_mean",
    "log_prob",
)


class Diverged(RuntimeError):
    """A non-finite loss, parameter or uncertainty; `what` names it."""

    def __init__(self, what: str) -> None:
        super().__init__(what)
        self.what = what


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        from flightuq.errors import ConfigError

        raise ConfigError(
            "--device cuda: no CUDA device is available to torch here (allowed: cpu, cuda, auto)"
        )
    return torch.device(name)


@dataclass
class Batch:
    obs: torch.Tensor
    act: torch.Tensor
    rew: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor

    @classmethod
    def from_numpy(cls, arrays: tuple[np.ndarray, ...], device: torch.device) -> Batch:
        return cls(*(torch.from_numpy(a).to(device, non_blocking=True) for a in arrays))


class EnsembleSAC:
    """The agent: networks, optimiser, and the update of the module docstring."""

    def __init__(self, obs_dim: int, act_dim: int, config: AgentConfig, *, for_training: bool = True) -> None:
        """`for_training=False` (inference: acting and uncertainty only) builds no optimiser: torch's Adam
        imports torch._dynamo, ~1.3 s of a small command's start-up."""
        config = config.resolved()
        self.config = config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.device = resolve_device(config.device)
        init = torch.Generator().manual_seed(config.seed)
        hidden = tuple(config.hidden_sizes)
        self.actor = SquashedGaussianActor(obs_dim, act_dim, hidden, generator=init).to(self.device)
        self.critic = GaussianCriticEnsemble(
            obs_dim,
            act_dim,
            config.ensemble_size,
            hidden,
            sigma_min=config.sigma_min,
            sigma_max=config.sigma_max,
            generator=init,
            hidden_matmul_dtype=None if config.matmul_precision == "float32" else torch.bfloat16,
        ).to(self.device)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_entropy_coef = torch.tensor(
            math.log(config.initial_entropy_coef), device=self.device, requires_grad=config.autotune_entropy
        )
        self.target_entropy = (
            -float(act_dim) if config.target_entropy is None else float(config.target_entropy)
        )
        # DSAC-T's running mean of each member's sigma (sets the target clip and the gradient scale).
        self.mean_sigma = torch.zeros(config.ensemble_size, device=self.device)
        self.updates = 0
        self.noise = torch.Generator(device=self.device).manual_seed(noise_seed(config.seed, 0))
        self.cvar_coef = losses.cvar_coefficient(config.cvar_alpha)

        groups = [
            {"params": list(self.critic.parameters()), "lr": config.critic_lr},
            {"params": list(self.actor.parameters()), "lr": config.actor_lr},
        ]
        if config.autotune_entropy:
            groups.append({"params": [self.log_entropy_coef], "lr": config.entropy_lr})
        # One fused Adam over every parameter: a handful of kernels per step instead of one per tensor.
        self.optimizer = torch.optim.Adam(groups, **_fast_adam_kwargs(self.device)) if for_training else None
        self._online = list(self.critic.parameters())
        self._target = list(self.target_critic.parameters())

    # ----------------------------------------------------------------------------------------------
    # Acting

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions in [-1, 1]^act_dim for a batch of observations (B, obs_dim)."""
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.device).reshape(
            -1, self.obs_dim
        )
        if deterministic:
            return self.actor.act(obs_t).cpu().numpy()
        noise = torch.randn(obs_t.shape[0], self.act_dim, generator=self.noise, device=self.device)
        return self.actor.sample(obs_t, noise)[0].cpu().numpy()

    def uncertainty(self, obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) of the online critic ensemble for a batch of (s, a)."""
        return ensemble_uncertainty(self.critic, obs, act)

    # ----------------------------------------------------------------------------------------------
    # Learning

    def update(self, batch: Batch, lambda_e: float, lambda_a: float) -> list[float]:
        """One gradient step (module docstring); returns the UPDATE_STATS values. Raises `Diverged`
        before touching any parameter if a loss or uncertainty is not finite."""
        # One function on purpose (over 80 lines): it reads top to bottom against the algorithm's equations,
        # in their order (targets, critic, actor, entropy, Polyak), as CleanRL's SAC does.
        cfg = self.config
        B = batch.obs.shape[0]
        entropy_coef = self.log_entropy_coef.detach().exp()

        # 1. actions for the target (s') and for the actor loss (s), one noise draw for both
        noise = torch.randn(2 * B, self.act_dim, generator=self.noise, device=self.device)
        with torch.no_grad():
            next_act, next_log_prob = self.actor.sample(batch.next_obs, noise[B:])
        pi_act, log_prob = self.actor.sample(batch.obs, noise[:B])

        # 2. all online critics on [(s, a); (s, a~)]; parameter gradients from the (s, a) rows only
        mu_all, sigma_all = self.critic(
            torch.cat([batch.obs, batch.obs]), torch.cat([batch.act, pi_act]), weight_grad_rows=B
        )
        mu, sigma, mu_pi, sigma_pi = mu_all[:, :B], sigma_all[:, :B], mu_all[:, B:], sigma_all[:, B:]

        with torch.no_grad():
            # 3. uncertainty of the replayed pairs, 4. shaped reward
            u_e, u_a = from_members(mu.detach(), sigma.detach())
            reward = batch.rew + lambda_e * u_e - lambda_a * u_a
            # 5. target distribution and the two targets
            mu_next, sigma_next = self._target_return(batch.next_obs, next_act)
            draw = torch.randn(B, generator=self.noise, device=self.device)
            if cfg.target_noise_clip is not None:
                draw.clamp_(-cfg.target_noise_clip, cfg.target_noise_clip)
            z_next = mu_next + sigma_next * draw
            discount = cfg.gamma * (1.0 - batch.terminated)
            soft = entropy_coef * next_log_prob
            y_mean = reward + discount * (mu_next - soft)
            y_sample = reward + discount * (z_next - soft)
            batch_sigma = sigma.detach().mean(dim=1)
            if self.updates == 0:
                self.mean_sigma.copy_(batch_sigma)
            else:
                self.mean_sigma.lerp_(batch_sigma, cfg.mean_sigma_rate)

        # 6. losses
        if cfg.critic_loss == "dsac":
            critic_loss = losses.dsac_critic_loss(
                mu,
                sigma,
                y_mean,
                y_sample,
                self.mean_sigma,
                cfg.target_clip_sigmas,
                mean_loss=cfg.mean_loss,
                huber_delta=cfg.huber_delta,
            )
        else:
            critic_loss = losses.gaussian_nll_critic_loss(
                mu, sigma, y_sample, self.mean_sigma, cfg.target_clip_sigmas
            )
        risk_value = losses.gaussian_cvar(mu_pi, sigma_pi, cfg.cvar_alpha).mean(dim=0)
        actor_loss = (entropy_coef * log_prob - risk_value).mean()
        entropy_loss = -(self.log_entropy_coef * (log_prob.detach() + self.target_entropy)).mean()

        stats = torch.stack(
            [
                critic_loss.detach(),
                actor_loss.detach(),
                entropy_loss.detach(),
                entropy_coef,
                u_e.mean(),
                u_a.mean(),
                mu.detach().mean(),
                sigma.detach().mean(),
                log_prob.detach().mean(),
            ]
        ).tolist()
        if not all(map(math.isfinite, stats)):
            bad = [f"{n} = {v}" for n, v in zip(UPDATE_STATS, stats, strict=True) if not math.isfinite(v)]
            raise Diverged(", ".join(bad))

        # 7. one backward for all three losses, one optimiser step, Polyak averaging
        self.optimizer.zero_grad(set_to_none=True)
        total = critic_loss + actor_loss + entropy_loss if cfg.autotune_entropy else critic_loss + actor_loss
        total.backward()
        self.optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._target, self._online, cfg.tau)
        self.updates += 1
        return stats

    def _target_return(
        self, next_obs: torch.Tensor, next_act: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu', sigma') of the target ensemble at (s', a') under the configured target rule."""
        cfg = self.config
        target = self.target_critic
        weights, biases = list(target.weights), list(target.biases)
        if cfg.target_rule == "pair_min":
            # Only the chosen pair is evaluated: 2 members' FLOPs instead of N.
            pair = torch.randperm(cfg.ensemble_size, generator=self.noise, device=self.device)[:2]
            weights = [w.index_select(0, pair) for w in weights]
            biases = [b.index_select(0, pair) for b in biases]
        x = torch.cat([next_obs, next_act], dim=-1).expand(len(weights[0]), -1, -1)
        mu, sigma = target.forward_members(x, weights, biases)
        return losses.next_state_return(mu, sigma, cfg.target_rule, cfg.target_std_k)

    def parameters_finite(self) -> str | None:
        """None if every parameter is finite, else the name of the first that is not."""
        for prefix, module in (
            ("actor", self.actor),
            ("critic", self.critic),
            ("target_critic", self.target_critic),
        ):
            for name, p in module.named_parameters():
                if not bool(torch.isfinite(p).all()):
                    return f"{prefix}.{name}"
        if not math.isfinite(float(self.log_entropy_coef.detach())):
            return "log_entropy_coef"
        return None

    # ----------------------------------------------------------------------------------------------
    # State (for checkpoints): flat name -> tensor, all of it needed to continue training exactly

    def state_tensors(self) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for prefix, module in (
            ("actor", self.actor),
            ("critic", self.critic),
            ("target_critic", self.target_critic),
        ):
            for name, t in module.state_dict().items():
                out[f"{prefix}.{name}"] = t
        out["log_entropy_coef"] = self.log_entropy_coef.detach()
        out["mean_sigma"] = self.mean_sigma
        out["updates"] = torch.tensor(self.updates, dtype=torch.int64)
        out["noise_rng"] = self.noise.get_state()
        optimizer_state = {} if self.optimizer is None else self.optimizer.state_dict()["state"]
        for idx, state in optimizer_state.items():
            for key, t in state.items():
                out[f"optim.{idx}.{key}"] = torch.as_tensor(t)
        return {k: v.detach().cpu().contiguous().clone() for k, v in out.items()}

    def load_weights(self, tensors: dict[str, torch.Tensor], *, optimiser: bool = False) -> None:
        """Start from another run's `state_tensors`: the networks, targets, alpha and `mean_sigma` (the
        critics' running sigma belongs to their weights), with `optimiser` its Adam moments too. The update
        count and the noise generator stay this run's own (it counts from 0 on its own seed)."""
        chosen = {k: v for k, v in tensors.items() if optimiser or not k.startswith("optim.")}
        own = {"updates": torch.tensor(self.updates, dtype=torch.int64), "noise_rng": self.noise.get_state()}
        self.load_state_tensors({**chosen, **own})

    def load_state_tensors(
        self, tensors: dict[str, torch.Tensor], *, for_training: bool = True
    ) -> str | None:
        """Restore `state_tensors`: the networks, alpha, `mean_sigma` and the update count, and for training
        (not `for_training=False`, inference) the optimiser and the noise generator too. A generator state
        from another kind of device (its size differs: 5056 bytes on CPU, 16 on CUDA) cannot be restored,
        so the generator is re-seeded from the run seed and the update count, and the returned line says so
        (None otherwise)."""
        for prefix, module in (
            ("actor", self.actor),
            ("critic", self.critic),
            ("target_critic", self.target_critic),
        ):
            module.load_state_dict(
                {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
            )
        with torch.no_grad():
            self.log_entropy_coef.copy_(tensors["log_entropy_coef"])
            self.mean_sigma.copy_(tensors["mean_sigma"])
        self.updates = int(tensors["updates"])
        if not for_training:
            return None
        assert self.optimizer is not None, "built with for_training=False"
        sd = self.optimizer.state_dict()
        state: dict[int, dict[str, torch.Tensor]] = {}
        for k, v in tensors.items():
            if k.startswith("optim."):
                _, idx, key = k.split(".", 2)
                state.setdefault(int(idx), {})[key] = v
        sd["state"] = state
        self.optimizer.load_state_dict(sd)
        saved = tensors["noise_rng"]
        if saved.numel() == self.noise.get_state().numel():
            self.noise.set_state(saved)
            return None
        self.noise.manual_seed(noise_seed(self.config.seed, self.updates))
        return (
            f"noise generator state of {saved.numel()} bytes was written on another kind of device than "
            f"{self.device.type}; re-seeded it from seed {self.config.seed} and update {self.updates}"
        )


def noise_seed(seed: int, updates: int) -> int:
    """Seed of the noise generator: the run seed's at the start, one per update count on a re-seed."""
    return seed + 1 + 1_000_003 * updates


def _fast_adam_kwargs(device: torch.device) -> dict[str, bool]:
    """fused=True where this torch supports it on the device (CPU fused Adam exists from torch 2.4)."""
    try:
        torch.optim.Adam([torch.zeros(1, device=device, requires_grad=True)], fused=True)
        return {"fused": True}
    except (RuntimeError, TypeError):
        return {"foreach": True}
