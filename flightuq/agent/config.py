"""Run configuration: the agent's hyperparameters and the training loop's settings, validated up front.

Every bad value raises `ConfigError` naming the option (its CLI flag) and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from flightuq.agent.losses import CRITIC_LOSSES, TARGET_RULES
from flightuq.agent.schedules import SCHEDULES
from flightuq.errors import ConfigError

MATMUL_PRECISIONS = ("auto", "float32", "bfloat16")


@dataclass
class AgentConfig:
    """Hyperparameters of the ensemble distributional SAC (defaults: SB3/CleanRL SAC where they apply)."""

    ensemble_size: int = 5  # N Gaussian critics
    hidden_sizes: tuple[int, ...] = (256, 256)  # actor and each critic
    gamma: float = 0.99
    # Polyak rate of the target critics. The targets' time constant in environment steps is
    # 1 / (tau * updates_per_step): SB3/CleanRL's 0.005 at one update per step gives 200; at our 0.25
    # updates per step 0.005 gave 800, and Q still rose at 100 k steps (one value-scale time constant
    # 1 / (tau (1 - gamma)) = 20 k updates) while 2 of 6 runs dipped below 90 % success; 0.02 restores
    # the 200 and those runs held >= 97 % (tools/learning_curve.py, README).
    tau: float = 0.02
    batch_size: int = 256
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    entropy_lr: float = 3e-4
    initial_entropy_coef: float = 1.0  # SAC's alpha at the start (SB3's default)
    autotune_entropy: bool = True  # tune alpha towards target_entropy
    target_entropy: float | None = None  # None: -act_dim
    # The actor maximises mean_i CVaR_alpha(Z_i); 1 = the risk-neutral mean. 0.5 measured on the paper task
    # (seed 0, 50 k steps): risk-neutral evaluations swung 83-100 % success as the policy grazed the
    # detector; at 0.5 it keeps ~30-38 km away and held 98-100 % from 25 k steps on.
    cvar_alpha: float = 0.5
    critic_loss: str = "dsac"  # "dsac" (DSAC-T) or "nll" (Gaussian NLL)
    # Next-state target (losses.next_state_return). Measured (tools/learning_curve.py, README) with the
    # scenario's detection penalty charged on detection: with "pair_min" runs dipped below 90 % now and
    # then, early (44 % at 20 k) or late (72 % at 150 k), and recovered. "mean_minus_std" (k = 1) kept two
    # early-dipping seeds at 100 % to 60 k, but other seeds dipped later (3 % at 90 k; with lambda_a 0.01
    # or 0.03 added, 84 % at 90 k and 89 % at 70 k) and it evaluates all N target members (~8 % of a
    # step), so pair_min stays the default. With the penalty charged as its expectation (the bundled
    # scenarios), all six pair_min runs held >= 95 %.
    target_rule: str = "pair_min"
    target_std_k: float = 1.0  # k of "mean_minus_std"
    sigma_min: float = 0.1  # sigma = softplus(raw) + sigma_min
    sigma_max: float | None = None  # optional cap on sigma
    target_clip_sigmas: float = 3.0  # sampled target clipped to +-c * mean sigma around the mean
    mean_sigma_rate: float = 0.005  # rate of the running mean of each member's sigma (DSAC-T's tau_b)
    lambda_e: float = 0.0  # initial exploration weight: r_e = r + lambda_e(t) u_e
    lambda_e_schedule: str = "exp"
    lambda_e_decay_steps: int = 50_000  # T of the schedule (environment steps)
    lambda_e_step_factor: float = 0.1  # factor of the "step" schedule
    lambda_a: float = 0.0  # aleatoric penalty: r_a = r - lambda_a u_a
    buffer_capacity: int = 1_000_000
    learning_starts: int = 2_000  # environment steps of uniform random actions before updates begin
    updates_per_step: float = 0.25  # gradient steps per environment step (update-to-data ratio)
    device: str = "cpu"  # cpu | cuda | auto
    # Matmul inputs of the critics' hidden-to-hidden layers: "float32", or "bfloat16" (mixed precision:
    # float32 accumulation, parameters, bias, activations and losses). "auto" is bfloat16 on a CPU with
    # AMX tiles (7x the float32 matmul rate measured here), float32 elsewhere; a run records the precision
    # it resolved to (`resolved`), so a resumed or reloaded run keeps it.
    matmul_precision: str = "auto"
    torch_threads: int = 1
    seed: int = 0

    def resolved(self) -> AgentConfig:
        """This config with "auto" settings replaced by what they pick on this machine."""
        if self.matmul_precision != "auto":
            return self
        return dataclasses.replace(self, matmul_precision=auto_matmul_precision(self.device))

    def validate(self) -> AgentConfig:
        """Raise ConfigError on the first bad value; returns self."""
        _check(self.ensemble_size >= 2, "--ensemble", "must be an integer >= 2", self.ensemble_size)
        _check(
            len(self.hidden_sizes) >= 1 and all(h >= 1 for h in self.hidden_sizes),
            "--hidden",
            "must be one or more positive layer widths",
            self.hidden_sizes,
        )
        _check(0.0 <= self.gamma < 1.0, "--gamma", "must be in [0, 1)", self.gamma)
        _check(0.0 < self.tau <= 1.0, "--tau", "must be in (0, 1]", self.tau)
        _check(self.batch_size >= 1, "--batch-size", "must be >= 1", self.batch_size)
        for name, v in (
            ("--actor-lr", self.actor_lr),
            ("--critic-lr", self.critic_lr),
            ("--entropy-lr", self.entropy_lr),
            ("--entropy-coef", self.initial_entropy_coef),
        ):
            _check(math.isfinite(v) and v > 0.0, name, "must be > 0", v)
        _check(0.0 < self.cvar_alpha <= 1.0, "--cvar-alpha", "must be in (0, 1]", self.cvar_alpha)
        _check(
            self.critic_loss in CRITIC_LOSSES,
            "--critic-loss",
            "must be one of " + ", ".join(CRITIC_LOSSES),
            self.critic_loss,
        )
        _check(
            self.target_rule in TARGET_RULES,
            "--target-rule",
            "must be one of " + ", ".join(TARGET_RULES),
            self.target_rule,
        )
        _check(self.target_std_k >= 0.0, "--target-std-k", "must be >= 0", self.target_std_k)
        _check(self.sigma_min > 0.0, "--sigma-min", "must be > 0", self.sigma_min)
        _check(
            self.sigma_max is None or self.sigma_max > self.sigma_min,
            "--sigma-max",
            "must be greater than --sigma-min",
            self.sigma_max,
        )
        _check(self.target_clip_sigmas > 0.0, "--target-clip-sigmas", "must be > 0", self.target_clip_sigmas)
        _check(
            0.0 < self.mean_sigma_rate <= 1.0, "mean_sigma_rate", "must be in (0, 1]", self.mean_sigma_rate
        )
        _check(
            math.isfinite(self.lambda_e) and self.lambda_e >= 0.0, "--lambda-e", "must be >= 0", self.lambda_e
        )
        _check(
            self.lambda_e_schedule in SCHEDULES,
            "--lambda-e-schedule",
            "must be one of " + ", ".join(SCHEDULES),
            self.lambda_e_schedule,
        )
        _check(
            self.lambda_e_decay_steps >= 1,
            "--lambda-e-decay-steps",
            "must be >= 1",
            self.lambda_e_decay_steps,
        )
        _check(
            0.0 <= self.lambda_e_step_factor <= 1.0,
            "--lambda-e-step-factor",
            "must be in [0, 1]",
            self.lambda_e_step_factor,
        )
        _check(
            math.isfinite(self.lambda_a) and self.lambda_a >= 0.0, "--lambda-a", "must be >= 0", self.lambda_a
        )
        _check(
            1 <= self.buffer_capacity <= 10_000_000,
            "--buffer-capacity",
            "must be in [1, 10000000]",
            self.buffer_capacity,
        )
        _check(self.learning_starts >= 0, "--learning-starts", "must be >= 0", self.learning_starts)
        _check(self.updates_per_step > 0.0, "--updates-per-step", "must be > 0", self.updates_per_step)
        _check(
            self.device in ("cpu", "cuda", "auto"), "--device", "must be one of cpu, cuda, auto", self.device
        )
        _check(self.torch_threads >= 1, "--threads", "must be >= 1", self.torch_threads)
        _check(
            self.matmul_precision in MATMUL_PRECISIONS,
            "--matmul-precision",
            "must be one of " + ", ".join(MATMUL_PRECISIONS),
            self.matmul_precision,
        )
        return self


@dataclass
class TrainConfig:
    """The training loop around the agent: environment, budget, logging and checkpoints."""

    scenario: str = "paper"
    env_id: str = "flightuq/HeadingKinematic-v0"
    num_envs: int = 8  # aircraft flown in parallel by the vector env
    total_steps: int = 200_000  # environment steps (summed over the vector env)
    checkpoint_interval: int = 10_000
    keep_checkpoints: int = 2
    log_interval: int = 1_000
    eval_interval: int = 0  # 0: no periodic evaluation
    eval_episodes: int = 100
    progress: bool = True
    agent: AgentConfig = field(default_factory=AgentConfig)

    def validate(self) -> TrainConfig:
        _check(self.num_envs >= 1, "--num-envs", "must be >= 1", self.num_envs)
        _check(self.total_steps >= 1, "--steps", "must be a positive integer", self.total_steps)
        _check(self.checkpoint_interval >= 1, "--checkpoint-every", "must be >= 1", self.checkpoint_interval)
        _check(self.keep_checkpoints >= 1, "--keep-checkpoints", "must be >= 1", self.keep_checkpoints)
        _check(self.log_interval >= 1, "--log-every", "must be >= 1", self.log_interval)
        _check(
            self.eval_interval >= 0,
            "--eval-every",
            "must be >= 0 (0 turns evaluation off)",
            self.eval_interval,
        )
        _check(self.eval_episodes >= 1, "--eval-episodes", "must be >= 1", self.eval_episodes)
        self.agent.validate()
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of to_dict (as read back from a run folder's config.json)."""
        agent = dict(data.get("agent", {}))
        if "hidden_sizes" in agent:
            agent["hidden_sizes"] = tuple(agent["hidden_sizes"])
        known_agent = {f.name for f in dataclasses.fields(AgentConfig)}
        known_train = {f.name for f in dataclasses.fields(cls)}
        for k in agent:
            _check(k in known_agent, f"config agent.{k}", "unknown key", k)
        for k in data:
            _check(k in known_train, f"config {k}", "unknown key", k)
        return cls(**{**data, "agent": AgentConfig(**agent)})


def auto_matmul_precision(device: str) -> str:
    """bfloat16 where its matmuls were measured to pay: CPUs with AMX tiles (Sapphire Rapids and later
    Xeons), whose bfloat16 bmm ran 7x float32's here. Elsewhere float32: without AMX, bfloat16 matmuls on a
    CPU are emulated or at most ~2x, and on CUDA the mixed path has not been measured."""
    import torch

    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return "float32"
    has_amx = getattr(torch.cpu, "_is_amx_tile_supported", None)  # private torch API; absent: no AMX
    return "bfloat16" if has_amx is not None and has_amx() else "float32"


def _check(ok: bool, option: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"{option}: {allowed} (got {value!r})")
