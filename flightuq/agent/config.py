"""Run configuration: the agent's hyperparameters and the training loop's settings, validated up front.

Each field is declared once with `option(default, help, ...)`: its default, its help text, its command-line
flag (`--` + the name with dashes, unless `flag` says otherwise), its allowed values and whether a resumed run
may change it. `flightuq.agent.options` builds `flightuq train`'s options from these fields. Every bad value
raises `ConfigError` naming the option's flag and what is allowed.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from flightuq.agent.schedules import SCHEDULES
from flightuq.arguments import MAX_GRID_POINTS, grid_shape
from flightuq.errors import ConfigError

# The losses' choices (implemented in `losses`; named here so that the config imports no torch).
TARGET_RULES = ("pair_min", "mean_minus_std", "mean")
CRITIC_LOSSES = ("dsac", "nll")
MEAN_LOSSES = ("mse", "huber")

MATMUL_PRECISIONS = ("auto", "float32", "bfloat16")
DEVICES = ("cpu", "cuda", "auto")

# `--backend` names and their Gymnasium ids (flightuq.registration.BACKENDS; not imported, so that the command
# line's parser imports no gymnasium).
BACKEND_IDS = {"kinematic": "flightuq/HeadingKinematic-v0", "jsbsim": "flightuq/HeadingJSBSim-v0"}
WORKER_PLACES = ("local", "ray")


def option(
    default: Any,
    help: str,
    *,
    flag: str | None = None,
    choices: tuple[str, ...] | None = None,
    resumable: bool = False,
) -> Any:
    """A config field with its help text; `resumable`: `--resume` may change it (it does not change the
    algorithm, only the budget, logging or where it runs)."""
    return field(
        default=default, metadata={"help": help, "flag": flag, "choices": choices, "resumable": resumable}
    )


def flag_of(f: dataclasses.Field) -> str:
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


class FieldError(ConfigError):
    """A bad config value: the message names the field by its flag (the command line's word for it);
    `field`, `allowed` and `value` let a sweep config name it by its key instead."""

    def __init__(self, field_name: str, flag: str, allowed: str, value: Any) -> None:
        super().__init__(f"{flag}: {allowed} (got {value!r})")
        self.field, self.allowed, self.value = field_name, allowed, value


class _Validated:
    """`_check` names the failing field by its command-line flag; `choices` fields are checked in one loop."""

    def _check(self, name: str, ok: bool, allowed: str) -> None:
        if not ok:
            f = next(f for f in dataclasses.fields(self) if f.name == name)  # type: ignore[arg-type]
            raise FieldError(name, flag_of(f), allowed, getattr(self, name))

    def _check_choices(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            self._check_choices_of(f.name)

    def _check_choices_of(self, name: str) -> None:
        f = next(f for f in dataclasses.fields(self) if f.name == name)  # type: ignore[arg-type]
        allowed = f.metadata.get("choices")
        if allowed:
            self._check(f.name, getattr(self, f.name) in allowed, "must be one of " + ", ".join(allowed))


@dataclass
class AgentConfig(_Validated):
    """Hyperparameters of the ensemble distributional SAC (defaults: SB3/CleanRL SAC where they apply)."""

    ensemble_size: int = option(5, "number of Gaussian critics N >= 2", flag="--ensemble")
    hidden_sizes: tuple[int, ...] = option(
        (256, 256), "hidden layer widths of the actor and each critic", flag="--hidden"
    )
    gamma: float = option(0.99, "discount factor")
    # 0.02 at 0.25 updates per step gives the targets the time constant of SB3/CleanRL's 0.005 at one.
    tau: float = option(0.02, "Polyak rate of the target critics")
    batch_size: int = option(256, "minibatch size")
    actor_lr: float = option(3e-4, "actor learning rate")
    critic_lr: float = option(3e-4, "critic learning rate")
    entropy_lr: float = option(3e-4, "learning rate of the entropy coefficient")
    initial_entropy_coef: float = option(1.0, "initial SAC entropy coefficient alpha", flag="--entropy-coef")
    autotune_entropy: bool = option(
        True, "keep the entropy coefficient fixed (no tuning)", flag="--fixed-entropy"
    )
    target_entropy: float | None = option(None, "entropy target of the tuning; none: -action dimension")
    # 0.5 kept the learned detour clear of the detector where the risk-neutral mean (1) grazed it.
    cvar_alpha: float = option(
        0.5, "the actor maximises mean_i CVaR_alpha(Z_i), alpha in (0, 1]; 1 = risk-neutral"
    )
    critic_loss: str = option("dsac", "dsac (DSAC-T) or nll (Gaussian NLL)", choices=CRITIC_LOSSES)
    # mse: TD errors past DSAC-v2's Huber delta are rare here and want their full gradient (losses.mean_fit).
    mean_loss: str = option("mse", "the dsac loss' mean term: mse, or huber (DSAC-v2)", choices=MEAN_LOSSES)
    huber_delta: float = option(50.0, "delta of --mean-loss huber (DSAC-v2: 50)")
    # pair_min is DSAC-T's clipped double-Q on a random pair, and evaluates 2 target members instead of N.
    target_rule: str = option(
        "pair_min",
        "next-state target: pair_min (lower-mean member of a random pair), mean_minus_std (ensemble mean - "
        "k std), mean",
        choices=TARGET_RULES,
    )
    target_std_k: float = option(1.0, "k of --target-rule mean_minus_std")
    sigma_min: float = option(0.1, "sigma = softplus(raw) + sigma_min")
    sigma_max: float | None = option(None, "optional cap on sigma")
    target_clip_sigmas: float = option(3.0, "sampled target clipped to +-c mean sigma around the mean")
    # None: the sampled target's own spread is the return's; the clip above already bounds its outliers.
    target_noise_clip: float | None = option(
        None, "clamp the sampled target's standard-normal draw to +-this (DSAC-v2: 3)"
    )
    mean_sigma_rate: float = option(0.005, "rate of the running mean of each member's sigma (DSAC-T's tau_b)")
    lambda_e: float = option(0.0, "initial epistemic exploration weight: r + lambda_e(t) u_e")
    lambda_e_schedule: str = option("exp", "annealing of lambda_e", choices=SCHEDULES)
    lambda_e_decay_steps: int = option(
        50_000, "schedule time T in env steps: linear reaches 0 at T, exp decays as exp(-t/T), step every T"
    )
    lambda_e_step_factor: float = option(0.1, "factor of the step schedule")
    lambda_a: float = option(0.0, "aleatoric penalty weight: r - lambda_a u_a")
    buffer_capacity: int = option(1_000_000, "replay buffer size (transitions)", resumable=True)
    learning_starts: int = option(2_000, "env steps of uniform random actions before updates begin")
    updates_per_step: float = option(0.25, "gradient steps per env step (update-to-data ratio)")
    device: str = option("cpu", "torch device", choices=DEVICES, resumable=True)
    # A run records the precision "auto" resolved to (`resolved`), so a resumed or reloaded run keeps it.
    matmul_precision: str = option(
        "auto",
        "critic hidden-layer matmul inputs: auto (bfloat16 on CPUs with AMX, else float32), float32, or "
        "bfloat16 (mixed precision)",
        choices=MATMUL_PRECISIONS,
    )
    torch_threads: int = option(1, "torch CPU threads", flag="--threads", resumable=True)
    seed: int = option(0, "seed of the networks, the noise and the environments")

    def resolved(self) -> AgentConfig:
        """This config with "auto" settings replaced by what they pick on this machine."""
        if self.matmul_precision != "auto":
            return self
        return dataclasses.replace(self, matmul_precision=auto_matmul_precision(self.device))

    def validate(self) -> AgentConfig:
        """Raise ConfigError on the first bad value; returns self."""
        c = self._check
        c("ensemble_size", self.ensemble_size >= 2, "must be an integer >= 2")
        c(
            "hidden_sizes",
            len(self.hidden_sizes) >= 1 and all(h >= 1 for h in self.hidden_sizes),
            "must be one or more positive layer widths",
        )
        c("gamma", 0.0 <= self.gamma < 1.0, "must be in [0, 1)")
        c("tau", 0.0 < self.tau <= 1.0, "must be in (0, 1]")
        c("batch_size", self.batch_size >= 1, "must be >= 1")
        for name in ("actor_lr", "critic_lr", "entropy_lr", "initial_entropy_coef", "huber_delta"):
            c(name, _positive(getattr(self, name)), "must be > 0")
        c("cvar_alpha", 0.0 < self.cvar_alpha <= 1.0, "must be in (0, 1]")
        self._check_choices()
        c("target_std_k", self.target_std_k >= 0.0, "must be >= 0")
        c("sigma_min", self.sigma_min > 0.0, "must be > 0")
        c(
            "sigma_max",
            self.sigma_max is None or self.sigma_max > self.sigma_min,
            "must be greater than --sigma-min",
        )
        c("target_clip_sigmas", self.target_clip_sigmas > 0.0, "must be > 0")
        c("target_noise_clip", self.target_noise_clip is None or self.target_noise_clip > 0.0, "must be > 0")
        c("mean_sigma_rate", 0.0 < self.mean_sigma_rate <= 1.0, "must be in (0, 1]")
        c("lambda_e", math.isfinite(self.lambda_e) and self.lambda_e >= 0.0, "must be >= 0")
        c("lambda_e_decay_steps", self.lambda_e_decay_steps >= 1, "must be >= 1")
        c("lambda_e_step_factor", 0.0 <= self.lambda_e_step_factor <= 1.0, "must be in [0, 1]")
        c("lambda_a", math.isfinite(self.lambda_a) and self.lambda_a >= 0.0, "must be >= 0")
        c("buffer_capacity", 1 <= self.buffer_capacity <= 10_000_000, "must be in [1, 10000000]")
        c("learning_starts", self.learning_starts >= 0, "must be >= 0")
        c("updates_per_step", self.updates_per_step > 0.0, "must be > 0")
        c("torch_threads", self.torch_threads >= 1, "must be >= 1")
        # numpy's and Gymnasium's generators take non-negative seeds only (and fail with a traceback).
        c("seed", isinstance(self.seed, int) and self.seed >= 0, "must be an integer >= 0")
        return self


@dataclass
class TrainConfig(_Validated):
    """The training loop around the agent: environment, budget, logging and checkpoints."""

    scenario: str = option("paper", "bundled scenario name or path to a .toml")
    # None until resolved (`resolved`): given alone, --backend sets --env and --env sets the backend.
    backend: str | None = option(
        None,
        "dynamics of the flightuq task: kinematic or jsbsim (sets --env to its id); none: the backend of --env",
        choices=tuple(BACKEND_IDS),
    )
    env_id: str = option(
        "flightuq/HeadingKinematic-v0",
        "Gymnasium id; the flightuq ids run on their native vector env",
        flag="--env",
    )
    num_envs: int = option(8, "aircraft flown in parallel by the vector env")
    init_from: str | None = option(
        None,
        "start from RUN's weights (actor, critics, targets, entropy coefficient; its final model, else its "
        "newest checkpoint) with a fresh optimiser; the run records its parent in parent.json",
        flag="--init-from",
    )
    init_buffer: bool = option(
        False, "with --init-from: also start from its replay buffer (the new run's capacity)"
    )
    init_optimiser: bool = option(
        False, "with --init-from: also carry its optimiser state (Adam moments) instead of a fresh one"
    )
    total_steps: int = option(
        200_000, "environment steps to train for (summed over the vector env)", flag="--steps", resumable=True
    )
    checkpoint_interval: int = option(
        10_000, "env steps between checkpoints", flag="--checkpoint-every", resumable=True
    )
    keep_checkpoints: int = option(2, "checkpoints kept in the run folder", resumable=True)
    log_interval: int = option(1_000, "env steps between metrics records", flag="--log-every", resumable=True)
    eval_interval: int = option(
        0, "env steps between evaluations (0: none)", flag="--eval-every", resumable=True
    )
    eval_episodes: int = option(100, "episodes per evaluation", resumable=True)
    progress: bool = option(True, "no progress bar", flag="--no-progress", resumable=True)
    # Snapshots only read the networks (a run trains the same with them as without), so a resume may add,
    # drop or resize them.
    field_steps: tuple[int, ...] = option(
        (),
        "env steps at which to write RUN/fields/step-<N>.npz, the heading-averaged u_e/u_a field of the "
        "policy (separated by commas or spaces, increasing, at most --steps; flightuq envs only)",
        resumable=True,
    )
    field_grid: str = option(
        "61x121", "NLATxNLON points of the --field-steps fields over the scenario's area", resumable=True
    )
    field_headings: int = option(36, "headings each --field-steps field point averages over", resumable=True)
    stop_on_runaway: bool = option(
        False,
        "stop training (as the divergence guard does, exit 3) when the critics run away: mean Q or u_e "
        "outside what the scenario's returns allow (flightuq/agent/runaway.py)",
        resumable=True,
    )
    # Where the FDMs run changes no transition (same seed and W: the same run), so a resume may move them.
    env_workers: int | None = option(
        None,
        "JSBSim FDM worker processes W, 1..--num-envs (none: the cores this process may use, at most "
        "--num-envs); --backend jsbsim only",
        resumable=True,
    )
    env_workers_on: str = option(
        "local",
        "where the JSBSim workers run: local processes, or ray actors (the learner stays on the driver)",
        choices=WORKER_PLACES,
        resumable=True,
    )
    env_address: str | None = option(
        None,
        "Ray cluster address of --env-workers-on ray (none: a local Ray instance)",
        flag="--address",
        resumable=True,
    )
    agent: AgentConfig = field(default_factory=AgentConfig)

    def with_backend_resolved(self) -> TrainConfig:
        """This config with `backend` read from `env_id` where not given (None for a non-flightuq id)."""
        backend = self.backend if self.backend is not None else backend_of(self.env_id)
        return dataclasses.replace(self, backend=backend)

    def resolved(self) -> TrainConfig:
        """`with_backend_resolved`, and the agent's "auto" settings resolved on this machine."""
        return dataclasses.replace(self.with_backend_resolved(), agent=self.agent.resolved())

    def validate(self) -> TrainConfig:
        c = self._check
        c("num_envs", self.num_envs >= 1, "must be >= 1")
        self._validate_backend()
        c("total_steps", self.total_steps >= 1, "must be a positive integer")
        c("checkpoint_interval", self.checkpoint_interval >= 1, "must be >= 1")
        c("keep_checkpoints", self.keep_checkpoints >= 1, "must be >= 1")
        c("log_interval", self.log_interval >= 1, "must be >= 1")
        c("eval_interval", self.eval_interval >= 0, "must be >= 0 (0 turns evaluation off)")
        c("eval_episodes", self.eval_episodes >= 1, "must be >= 1")
        steps = self.field_steps
        c(
            "field_steps",
            all(isinstance(s, int) and 1 <= s <= self.total_steps for s in steps)
            and all(a < b for a, b in itertools.pairwise(steps)),
            f"must be strictly increasing positive integers of at most --steps ({self.total_steps}), "
            "comma-separated, e.g. 100000,200000",
        )
        c(
            "field_steps",
            not steps or self.env_id.startswith("flightuq/"),
            f"needs a flightuq env (a scenario to draw the field over); --env is {self.env_id}",
        )
        c(
            "field_grid",
            field_grid_shape(self.field_grid) is not None,
            f"must be NLATxNLON, each 2..{MAX_GRID_POINTS}",
        )
        c("field_headings", self.field_headings >= 1, "must be >= 1")
        c("init_buffer", self.init_from is not None or not self.init_buffer, "needs --init-from RUN")
        c("init_optimiser", self.init_from is not None or not self.init_optimiser, "needs --init-from RUN")
        self.agent.validate()
        return self

    def _validate_backend(self) -> None:
        c = self._check
        c("backend", self.backend is None or self.backend in BACKEND_IDS, "must be one of kinematic, jsbsim")
        if self.backend is not None:
            c(
                "backend",
                self.env_id == BACKEND_IDS[self.backend],
                f"conflicts with --env {self.env_id} (the {self.backend} backend is {BACKEND_IDS[self.backend]}); "
                "give one of them",
            )
        jsbsim = (self.backend or backend_of(self.env_id)) == "jsbsim"
        only = "only with --backend jsbsim (the kinematic env steps every aircraft in one numpy batch)"
        c("env_workers", self.env_workers is None or jsbsim, only)
        c("env_workers_on", self.env_workers_on == "local" or jsbsim, only)
        self._check_choices_of("env_workers_on")
        c(
            "env_workers",
            self.env_workers is None or 1 <= self.env_workers <= self.num_envs,
            f"must be an integer from 1 to --num-envs ({self.num_envs} aircraft; a worker flies one or more)",
        )
        c(
            "env_address",
            self.env_address is None or self.env_workers_on == "ray",
            "only with --env-workers-on ray",
        )

    def field_shape(self) -> tuple[int, int]:
        """`field_grid` as (n_lat, n_lon); call on a validated config."""
        shape = field_grid_shape(self.field_grid)
        assert shape is not None, "validate() first"
        return shape

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of to_dict (as read back from a run folder's config.json)."""
        agent = dict(data.get("agent", {}))
        if "hidden_sizes" in agent:
            agent["hidden_sizes"] = tuple(agent["hidden_sizes"])
        data = dict(data)
        if "field_steps" in data:
            data["field_steps"] = tuple(data["field_steps"])
        known_agent = {f.name for f in dataclasses.fields(AgentConfig)}
        known_train = {f.name for f in dataclasses.fields(cls)}
        for k in agent:
            _known(k in known_agent, f"config agent.{k}")
        for k in data:
            _known(k in known_train, f"config {k}")
        if "backend" not in data and "env_id" in data:  # a run from before --backend: its env's
            data["backend"] = backend_of(data["env_id"])
        return cls(**{**data, "agent": AgentConfig(**agent)})


def backend_of(env_id: str) -> str | None:
    """The `--backend` name of a flightuq env id; None for any other Gymnasium id."""
    return next((name for name, id_ in BACKEND_IDS.items() if id_ == env_id), None)


def with_backend(config: TrainConfig, given: set[str]) -> TrainConfig:
    """`config` after the options named in `given` were put in: --backend given without --env sets the env
    id; --env given without --backend makes the backend follow it. Both given must agree (`validate`)."""
    if "backend" in given and "env_id" not in given and config.backend in BACKEND_IDS:
        return dataclasses.replace(config, env_id=BACKEND_IDS[config.backend])
    if "env_id" in given and "backend" not in given:
        return dataclasses.replace(config, backend=backend_of(config.env_id))
    return config


def fixed_changes(saved: TrainConfig, new: TrainConfig) -> list[tuple[dataclasses.Field, Any, Any]]:
    """(field, saved value, new value) for each setting that differs between a run's saved config and `new`
    although a resume may not change it (it would change the algorithm the run has been training with)."""
    changes = []
    for old_cfg, new_cfg in ((saved, new), (saved.agent, new.agent)):
        for f in dataclasses.fields(old_cfg):
            old, given = getattr(old_cfg, f.name), getattr(new_cfg, f.name)
            if f.name != "agent" and not f.metadata.get("resumable") and old != given:
                changes.append((f, old, given))
    return changes


def resume_conflicts(saved: TrainConfig, new: TrainConfig) -> list[str]:
    """One line for each of `fixed_changes`, in the command line's words."""
    return [
        f"{flag_of(f)} is {old!r} in this run and cannot change on resume (got {given!r}); "
        f"a resume may change {', '.join(resumable_flags())}"
        for f, old, given in fixed_changes(saved, new)
    ]


def resumable_flags() -> list[str]:
    return [
        flag_of(f)
        for cls in (TrainConfig, AgentConfig)
        for f in dataclasses.fields(cls)
        if f.metadata.get("resumable")
    ]


def nothing_learned(
    config: TrainConfig, steps: str = "--steps", starts: str = "--learning-starts"
) -> str | None:
    """Why a run of `config` would learn nothing (None where it learns): every one of its steps at or below
    learning_starts, the steps of uniform random actions before the first gradient step. `steps` and
    `starts` name the two settings as the command calls them."""
    starts_at = config.agent.learning_starts
    if config.total_steps > starts_at:
        return None
    unchanged = "; the parent's weights would come out unchanged" if config.init_from else ""
    return (
        f"{steps} {config.total_steps} is not above {starts} {starts_at} (the steps of uniform random actions "
        f"before the first gradient step): the run would learn nothing{unchanged}; give {steps} above "
        f"{starts_at}" + (" or a lower --learning-starts" if starts == "--learning-starts" else "")
    )


def auto_matmul_precision(device: str) -> str:
    """bfloat16 where its matmuls were measured to pay: CPUs with AMX tiles (Sapphire Rapids and later
    Xeons), whose bfloat16 bmm ran 7x float32's here. Elsewhere float32: without AMX, bfloat16 matmuls on a
    CPU are emulated or at most ~2x, and on CUDA the mixed path has not been measured."""
    import torch

    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return "float32"
    has_amx = getattr(torch.cpu, "_is_amx_tile_supported", None)  # private torch API; absent: no AMX
    return "bfloat16" if has_amx is not None and has_amx() else "float32"


def field_grid_shape(text: str) -> tuple[int, int] | None:
    """ "61x121" -> (61, 121); None unless two integers in 2..MAX_GRID_POINTS joined by an x."""
    shape = grid_shape(text)
    return shape if shape is not None and all(2 <= n <= MAX_GRID_POINTS for n in shape) else None


def _positive(v: float) -> bool:
    return math.isfinite(v) and v > 0.0


def _known(ok: bool, where: str) -> None:
    if not ok:
        raise ConfigError(f"{where}: unknown key")
