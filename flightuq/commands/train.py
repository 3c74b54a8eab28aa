"""`flightuq train`: train the ensemble distributional SAC agent (or `--resume RUN`)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flightuq.commands.fly import add_recording_options, connect_url
from flightuq.errors import ConfigError


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the uncertainty-aware SAC agent",
        description="Train Soft Actor-Critic with an ensemble of Gaussian distributional critics. The run "
        "folder gets config, metrics.jsonl, checkpoints, the final model and replay buffer.",
    )
    p.add_argument(
        "--scenario", default="paper", help="bundled scenario name or path to a .toml (default: paper)"
    )
    p.add_argument(
        "--env",
        dest="env_id",
        default="flightuq/HeadingKinematic-v0",
        help="Gymnasium id (default: the kinematic heading task, natively vectorised)",
    )
    p.add_argument("--steps", type=int, default=None, help="environment steps to train for (default 200000)")
    p.add_argument("--num-envs", type=int, default=8, help="aircraft flown in parallel (default 8)")
    p.add_argument("--ensemble", type=int, default=5, help="number of Gaussian critics N >= 2 (default 5)")
    p.add_argument(
        "--hidden", type=int, nargs="+", default=[256, 256], help="hidden layer widths (default 256 256)"
    )
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.02, help="Polyak rate of the target critics (default 0.02)")
    p.add_argument("--lr", type=float, default=3e-4, help="learning rate of actor, critics and entropy")
    p.add_argument("--entropy-coef", type=float, default=1.0, help="initial SAC entropy coefficient")
    p.add_argument(
        "--fixed-entropy", action="store_true", help="keep the entropy coefficient fixed (no tuning)"
    )
    p.add_argument(
        "--cvar-alpha",
        type=float,
        default=0.5,
        help="actor maximises mean_i CVaR_alpha(Z_i), alpha in (0, 1]; 1 = risk-neutral (default 0.5)",
    )
    p.add_argument("--critic-loss", default="dsac", help="dsac (DSAC-T, default) or nll (Gaussian NLL)")
    p.add_argument(
        "--target-rule",
        default="pair_min",
        help="next-state target: pair_min (lower-mean member of a random pair, default), "
        "mean_minus_std (ensemble mean - k std), mean",
    )
    p.add_argument("--target-std-k", type=float, default=1.0, help="k of --target-rule mean_minus_std")
    p.add_argument("--sigma-min", type=float, default=0.1)
    p.add_argument("--sigma-max", type=float, default=None)
    p.add_argument(
        "--lambda-e", type=float, default=0.0, help="initial epistemic exploration weight (r + lambda_e u_e)"
    )
    p.add_argument("--lambda-e-schedule", default="exp", help="constant, linear, exp (default) or step")
    p.add_argument(
        "--lambda-e-decay-steps",
        type=int,
        default=50_000,
        help="schedule time T in env steps: linear reaches 0 at T, exp decays as exp(-t/T), step every T",
    )
    p.add_argument("--lambda-e-step-factor", type=float, default=0.1, help="factor of the step schedule")
    p.add_argument("--lambda-a", type=float, default=0.0, help="aleatoric penalty weight (r - lambda_a u_a)")
    p.add_argument("--buffer-capacity", type=int, default=1_000_000)
    p.add_argument(
        "--learning-starts", type=int, default=2_000, help="random-action env steps before learning"
    )
    p.add_argument(
        "--updates-per-step", type=float, default=0.25, help="gradient steps per env step (default 0.25)"
    )
    p.add_argument("--checkpoint-every", type=int, default=10_000, help="env steps between checkpoints")
    p.add_argument("--log-every", type=int, default=1_000, help="env steps between metrics records")
    p.add_argument("--eval-every", type=int, default=0, help="env steps between evaluations (0: none)")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu (default), cuda or auto")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument(
        "--matmul-precision",
        default="auto",
        help="critic hidden-layer matmul inputs: auto (default: bfloat16 on CPUs with AMX, else float32), "
        "float32, or bfloat16 (mixed precision)",
    )
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/<scenario>-seed<seed>)")
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN",
        help="continue RUN from its last checkpoint (its saved config; --steps may extend it)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_recording_options(p, default=False)
    p.add_argument(
        "--field-every",
        type=int,
        default=25_000,
        help="env steps between u_e/u_a field snapshots in the recording (0: none; default 25000)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flightuq.agent.config import AgentConfig, TrainConfig
    from flightuq.agent.train import Trainer, TrainingDiverged

    if args.resume is not None:
        config_path = args.resume / "config.json"
        if not config_path.is_file():
            raise ConfigError(f"--resume {args.resume}: not a run folder (no config.json)")
        config = TrainConfig.from_dict(json.loads(config_path.read_text()))
        if args.steps is not None:
            config.total_steps = args.steps
        config.progress = not args.no_progress
        out = args.resume
    else:
        agent = AgentConfig(
            ensemble_size=args.ensemble,
            hidden_sizes=tuple(args.hidden),
            gamma=args.gamma,
            tau=args.tau,
            batch_size=args.batch_size,
            actor_lr=args.lr,
            critic_lr=args.lr,
            entropy_lr=args.lr,
            initial_entropy_coef=args.entropy_coef,
            autotune_entropy=not args.fixed_entropy,
            cvar_alpha=args.cvar_alpha,
            critic_loss=args.critic_loss,
            target_rule=args.target_rule,
            target_std_k=args.target_std_k,
            sigma_min=args.sigma_min,
            sigma_max=args.sigma_max,
            lambda_e=args.lambda_e,
            lambda_e_schedule=args.lambda_e_schedule,
            lambda_e_decay_steps=args.lambda_e_decay_steps,
            lambda_e_step_factor=args.lambda_e_step_factor,
            lambda_a=args.lambda_a,
            buffer_capacity=args.buffer_capacity,
            learning_starts=args.learning_starts,
            updates_per_step=args.updates_per_step,
            device=args.device,
            torch_threads=args.threads,
            matmul_precision=args.matmul_precision,
            seed=args.seed,
        )
        config = TrainConfig(
            scenario=args.scenario,
            env_id=args.env_id,
            num_envs=args.num_envs,
            total_steps=200_000 if args.steps is None else args.steps,
            checkpoint_interval=args.checkpoint_every,
            log_interval=args.log_every,
            eval_interval=args.eval_every,
            eval_episodes=args.eval_episodes,
            progress=not args.no_progress,
            agent=agent,
        )
        out = args.out or Path("runs") / f"{Path(args.scenario).stem}-seed{args.seed}"
    trainer = Trainer(config, out, resume=args.resume is not None)
    if args.resume is not None:
        print(f"resuming {out} from {trainer.resumed_from.name} (step {trainer.step})", file=sys.stderr)
    try:
        with _training_stream(args, trainer, out) as on_log:
            last = trainer.run(on_log=on_log)
    except TrainingDiverged as e:
        print(f"flightuq train: {e}", file=sys.stderr)
        return 3
    succ = last.get("success_rate")
    print(
        f"trained {trainer.step} steps in {trainer.elapsed_s:.0f} s: {trainer.episodes} episodes, "
        f"success rate (last 100) {'-' if succ is None else f'{100 * succ:.0f} %'}; model in {out}"
    )
    return 0


@contextlib.contextmanager
def _training_stream(args: argparse.Namespace, trainer: Any, out: Path) -> Iterator[Any]:
    """With --record / --rerun-connect / --rerun-spawn: the trainer's metrics and fields go to Rerun."""
    if not (args.record or args.rerun_connect is not None or args.rerun_spawn):
        yield None
        return
    from flightuq.recording import TrainingRecorder
    from flightuq.train_recording import TrainingStream

    agent = trainer.agent
    recorder = TrainingRecorder(
        out / "training.rrd" if args.record else None,
        recording_id=f"train-{out.name}-step{trainer.step}",
        scenario=trainer.scenario,
        connect=connect_url(args),
        spawn=args.rerun_spawn,
    )
    try:
        yield TrainingStream(
            recorder,
            trainer.scenario,
            lambda obs: agent.act(obs, deterministic=True),
            agent.uncertainty,
            args.field_every,
        )
    finally:
        recorder.close()
