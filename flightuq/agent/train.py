"""The training loop: a run folder, metrics, periodic checkpoints, resume, and the divergence guard.

Run folder layout (`out`):
    config.json          resolved TrainConfig            scenario.json    resolved scenario (flightuq envs)
    metrics.jsonl        one record per log interval     evals.jsonl      periodic evaluations (if enabled)
    checkpoints/step_<N>.safetensors + buffer_<N>.npz    the last `keep_checkpoints` of them
    model.safetensors + buffer.npz                       the final agent and replay buffer
    diverged.json        written when the divergence guard stops training

Steps are environment transitions (summed over the vector env's aircraft; reset steps of the next-step
autoreset are not transitions and are not stored).
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import platform
import time
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import load_checkpoint, save_checkpoint
from flightuq.agent.config import TrainConfig
from flightuq.agent.envs import check_spaces, make_vector_env, to_env_action
from flightuq.agent.sac import UPDATE_STATS, Batch, Diverged, EnsembleSAC
from flightuq.agent.schedules import scheduled_value
from flightuq.errors import ConfigError, FlightUQError
from flightuq.fileio import atomic_write

CHECKPOINT_DIR = "checkpoints"
MODEL_FILE = "model.safetensors"
BUFFER_FILE = "buffer.npz"


class TrainingDiverged(FlightUQError):
    """The divergence guard stopped training (the message says what, when, and the last good checkpoint)."""


def configure_runtime(threads: int) -> None:
    """One torch thread by default (2 threads ran 3-100x slower on these small nets here), and keep glibc
    from returning freed multi-MB activation buffers to the OS: otherwise each step re-faults them, which
    measured ~10 % of a gradient step as kernel time."""
    torch.set_num_threads(threads)
    if platform.system() == "Linux":
        try:
            libc = ctypes.CDLL("libc.so.6")
            libc.mallopt(-3, 32 * 1024 * 1024)  # M_MMAP_THRESHOLD: glibc's maximum
            libc.mallopt(-1, 1024 * 1024 * 1024)  # M_TRIM_THRESHOLD
        except (OSError, AttributeError):
            pass


def versions() -> dict[str, str]:
    import flightuq

    return {
        "flightuq": flightuq.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "python": platform.python_version(),
    }


def checkpoint_paths(run_dir: Path) -> list[tuple[int, Path, Path]]:
    """(step, checkpoint, buffer) of every complete checkpoint in a run, newest first."""
    found = []
    for p in (run_dir / CHECKPOINT_DIR).glob("step_*.safetensors"):
        step = int(p.stem.split("_")[1])
        buf = p.with_name(f"buffer_{step:010d}.npz")
        if buf.is_file():
            found.append((step, p, buf))
    return sorted(found, reverse=True)


class Trainer:
    """Owns the env, agent, buffer and run folder of one training run; `run()` trains to total_steps."""

    def __init__(
        self, config: TrainConfig, out: str | Path, *, resume: bool = False, env: Any = None
    ) -> None:
        # "auto" settings are resolved once, so config.json names the precision the run trains in.
        self.config = dataclasses.replace(config, agent=config.agent.resolved()).validate()
        self.out = Path(out)
        cfg, acfg = self.config, self.config.agent
        configure_runtime(acfg.torch_threads)
        self.scenario = None
        if cfg.env_id.startswith("flightuq/"):
            from flightuq.scenario import load_scenario

            self.scenario = load_scenario(cfg.scenario)
        self.env = env if env is not None else make_vector_env(cfg.env_id, cfg.num_envs, cfg.scenario)
        self.num_envs = self.env.num_envs
        self.obs_dim, self.act_dim, self.act_low, self.act_high = check_spaces(self.env)
        self.agent = EnsembleSAC(self.obs_dim, self.act_dim, acfg)
        self.buffer = ReplayBuffer(acfg.buffer_capacity, self.obs_dim, self.act_dim)
        self.rng = np.random.default_rng(acfg.seed)
        self.step = 0
        self.episodes = 0
        self.update_credit = 0.0
        self.recent: deque[tuple[float, float, float]] = deque(maxlen=100)  # (return, success, detected)
        self.elapsed_s = 0.0  # training wall time, evaluations excluded
        if resume:
            self._resume()
        else:
            self._create_run_dir()

    # ----------------------------------------------------------------------------------------------
    # Run folder

    def _create_run_dir(self) -> None:
        if (self.out / "config.json").exists():
            raise ConfigError(
                f"--out {self.out}: a run already exists there (use --resume {self.out} or a new --out)"
            )
        (self.out / CHECKPOINT_DIR).mkdir(parents=True, exist_ok=True)
        atomic_write(self.out / "config.json", json.dumps(self.config.to_dict(), indent=2))
        if self.scenario is not None:
            atomic_write(self.out / "scenario.json", json.dumps(self.scenario.to_dict(), indent=2))
        for name in ("metrics.jsonl", "evals.jsonl"):
            (self.out / name).write_text("")

    def _resume(self) -> None:
        found = checkpoint_paths(self.out)
        if not found:
            raise ConfigError(f"--resume {self.out}: no complete checkpoint in {self.out / CHECKPOINT_DIR}")
        step, ckpt, buf = found[0]
        tensors, meta = load_checkpoint(ckpt)
        self.agent.load_state_tensors(tensors)
        self.buffer = ReplayBuffer.load(buf, self.config.agent.buffer_capacity)
        self.step, self.episodes = meta["step"], meta["episodes"]
        self.update_credit, self.elapsed_s = meta["update_credit"], meta["elapsed_s"]
        self.rng.bit_generator.state = meta["numpy_rng"]
        self.recent.extend(tuple(r) for r in meta["recent_episodes"])
        # Records written after the checkpoint describe steps that will be trained again.
        for name in ("metrics.jsonl", "evals.jsonl"):
            path = self.out / name
            lines = path.read_text().splitlines() if path.exists() else []
            kept = [ln for ln in lines if ln.strip() and json.loads(ln)["step"] <= step]
            atomic_write(path, "".join(ln + "\n" for ln in kept))
        # The resumed run's config (total_steps may have been extended) is the run's config from now on.
        atomic_write(self.out / "config.json", json.dumps(self.config.to_dict(), indent=2))
        self.resumed_from = ckpt

    def _metadata(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "episodes": self.episodes,
            "updates": self.agent.updates,
            "update_credit": self.update_credit,
            "elapsed_s": self.elapsed_s,
            "numpy_rng": self.rng.bit_generator.state,
            "recent_episodes": [list(r) for r in self.recent],
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "action_low": self.act_low.tolist(),
            "action_high": self.act_high.tolist(),
            "scenario": None if self.scenario is None else self.scenario.to_dict(),
            "versions": versions(),
        }

    def save_checkpoint(self) -> Path:
        """Buffer first, then the checkpoint that names its step: a kill between the two leaves an unpaired
        buffer file, which `checkpoint_paths` ignores."""
        bad = self.agent.parameters_finite()
        if bad is not None:
            self._diverged(f"parameter {bad} is not finite")
        ckdir = self.out / CHECKPOINT_DIR
        self.buffer.save(ckdir / f"buffer_{self.step:010d}.npz")
        path = ckdir / f"step_{self.step:010d}.safetensors"
        save_checkpoint(path, self.agent.state_tensors(), self._metadata())
        for _, old_ckpt, old_buf in checkpoint_paths(self.out)[self.config.keep_checkpoints :]:
            old_ckpt.unlink(missing_ok=True)
            old_buf.unlink(missing_ok=True)
        return path

    def save_final(self) -> None:
        self.buffer.save(self.out / BUFFER_FILE)
        save_checkpoint(self.out / MODEL_FILE, self.agent.state_tensors(), self._metadata())

    def _diverged(self, what: str) -> None:
        found = checkpoint_paths(self.out)
        last = str(found[0][1]) if found else "none (no checkpoint was written yet)"
        record = {"step": self.step, "update": self.agent.updates, "what": what, "last_good_checkpoint": last}
        atomic_write(self.out / "diverged.json", json.dumps(record, indent=2))
        raise TrainingDiverged(
            f"training diverged at step {self.step} (gradient step {self.agent.updates}): {what}; "
            f"last good checkpoint: {last}"
        )

    # ----------------------------------------------------------------------------------------------
    # Training

    def lambda_e(self) -> float:
        a = self.config.agent
        return scheduled_value(
            a.lambda_e_schedule, a.lambda_e, self.step, a.lambda_e_decay_steps, a.lambda_e_step_factor
        )

    def run(self, on_log: Any = None) -> dict[str, Any]:
        """Train until total_steps; returns the last metrics record. Raises TrainingDiverged."""
        cfg, acfg = self.config, self.config.agent
        env = self.env
        # A fresh episode per aircraft; on resume, seeded by the step so resumed runs stay reproducible.
        obs, _ = env.reset(seed=int(acfg.seed * 1_000_003 + self.step))
        autoreset = np.zeros(self.num_envs, dtype=bool)
        ep_return = np.zeros(self.num_envs)
        next_log = (self.step // cfg.log_interval + 1) * cfg.log_interval
        next_ckpt = (self.step // cfg.checkpoint_interval + 1) * cfg.checkpoint_interval
        next_eval = (
            (self.step // cfg.eval_interval + 1) * cfg.eval_interval if cfg.eval_interval else math.inf
        )
        sums = np.zeros(len(UPDATE_STATS))
        n_updates = 0
        last: dict[str, Any] = {}
        window_t, window_step, window_updates = time.perf_counter(), self.step, self.agent.updates
        t_start = time.perf_counter() - self.elapsed_s
        bar = _progress(cfg, self.step)
        try:
            while self.step < cfg.total_steps:
                if self.step < acfg.learning_starts:
                    action = self.rng.uniform(-1.0, 1.0, (self.num_envs, self.act_dim)).astype(np.float32)
                else:
                    action = self.agent.act(obs)
                next_obs, reward, terminated, truncated, info = env.step(
                    to_env_action(action, self.act_low, self.act_high)
                )
                real = ~autoreset  # reset steps of the next-step autoreset carry no transition
                n_new = int(real.sum())
                self.buffer.add(obs[real], action[real], reward[real], next_obs[real], terminated[real])
                ep_return[real] += reward[real]
                for i in np.flatnonzero((terminated | truncated) & real):
                    self.recent.append(
                        (float(ep_return[i]), _flag(info, "success", i), _flag(info, "detected", i))
                    )
                    self.episodes += 1
                    ep_return[i] = 0.0
                autoreset = terminated | truncated
                obs = next_obs
                self.step += n_new
                bar.update(n_new)

                if self.step >= acfg.learning_starts and len(self.buffer) > 0:
                    self.update_credit += n_new * acfg.updates_per_step
                    lam_e = self.lambda_e()
                    while self.update_credit >= 1.0:
                        batch = Batch.from_numpy(
                            self.buffer.sample(acfg.batch_size, self.rng), self.agent.device
                        )
                        try:
                            sums += self.agent.update(batch, lam_e, acfg.lambda_a)
                        except Diverged as e:
                            self._diverged(f"{e.what} (lambda_e = {lam_e:g})")
                        n_updates += 1
                        self.update_credit -= 1.0

                if self.step >= next_log or self.step >= cfg.total_steps:
                    now = time.perf_counter()
                    dt = max(now - window_t, 1e-9)
                    last = self._record(
                        sums,
                        n_updates,
                        (self.step - window_step) / dt,
                        (self.agent.updates - window_updates) / dt,
                        now - t_start,
                    )
                    _append_jsonl(self.out / "metrics.jsonl", last)
                    bar.set_postfix_str(_postfix(last), refresh=False)
                    if on_log is not None:
                        on_log(last)
                    sums[:] = 0.0
                    n_updates = 0
                    window_t, window_step, window_updates = now, self.step, self.agent.updates
                    next_log = (self.step // cfg.log_interval + 1) * cfg.log_interval
                if self.step >= next_eval:
                    t_eval = time.perf_counter()
                    self._evaluate(t_eval - t_start)
                    next_eval = (self.step // cfg.eval_interval + 1) * cfg.eval_interval
                    # Evaluation time counts neither as training wall time nor against throughput.
                    t_start += time.perf_counter() - t_eval
                    window_t += time.perf_counter() - t_eval
                if self.step >= next_ckpt:
                    self.elapsed_s = time.perf_counter() - t_start
                    self.save_checkpoint()
                    next_ckpt = (self.step // cfg.checkpoint_interval + 1) * cfg.checkpoint_interval
            self.elapsed_s = time.perf_counter() - t_start
            self.save_checkpoint()
            self.save_final()
        finally:
            bar.close()
        return last

    def _record(
        self, sums: np.ndarray, n_updates: int, steps_per_s: float, updates_per_s: float, wall_s: float
    ) -> dict[str, Any]:
        rec: dict[str, Any] = {"step": self.step, "episodes": self.episodes, "updates": self.agent.updates}
        returns = [r[0] for r in self.recent]
        rec["return_mean"] = float(np.mean(returns)) if returns else None
        succ = [r[1] for r in self.recent if not math.isnan(r[1])]
        rec["success_rate"] = float(np.mean(succ)) if succ else None
        det = [r[2] for r in self.recent if not math.isnan(r[2])]
        rec["detection_rate"] = float(np.mean(det)) if det else None
        # Means over the gradient steps of this interval (the batch means of every update).
        means = sums / n_updates if n_updates else np.full(len(UPDATE_STATS), np.nan)
        rec.update({k: (float(v) if n_updates else None) for k, v in zip(UPDATE_STATS, means, strict=True)})
        rec["lambda_e"] = self.lambda_e()
        rec["lambda_a"] = self.config.agent.lambda_a
        rec["env_steps_per_s"] = steps_per_s
        rec["grad_steps_per_s"] = updates_per_s
        rec["wall_s"] = wall_s
        return rec

    def _evaluate(self, train_wall_s: float) -> None:
        from flightuq.agent.evaluate import evaluate_policy

        cfg = self.config
        result = evaluate_policy(
            lambda obs: to_env_action(self.agent.act(obs, deterministic=True), self.act_low, self.act_high),
            cfg.env_id,
            cfg.scenario,
            cfg.eval_episodes,
            seed=10_000 + cfg.agent.seed,
            uncertainty=self.agent.uncertainty,
            to_agent_action=self._to_agent_action,
        )
        result = {"step": self.step, "train_wall_s": train_wall_s, **result}
        _append_jsonl(self.out / "evals.jsonl", result)

    def _to_agent_action(self, env_action: np.ndarray) -> np.ndarray:
        return 2.0 * (env_action - self.act_low) / (self.act_high - self.act_low) - 1.0


def _flag(info: dict[str, Any], key: str, i: int) -> float:
    """info[key][i] as 1.0/0.0, NaN where the env does not report it."""
    if key not in info:
        return math.nan
    return float(bool(np.asarray(info[key])[i]))


def _append_jsonl(path: Path, record: dict[str, Any]) -> None:
    with path.open("a") as f:
        f.write(json.dumps(record) + "\n")


def _progress(cfg: TrainConfig, initial: int):
    from tqdm import tqdm

    return tqdm(
        total=cfg.total_steps,
        initial=initial,
        unit="step",
        disable=not cfg.progress,
        mininterval=1.0,
        dynamic_ncols=True,
        smoothing=0.05,
    )


def _postfix(rec: dict[str, Any]) -> str:
    succ = "-" if rec["success_rate"] is None else f"{100 * rec['success_rate']:.0f}%"
    ue = "-" if rec["u_e"] is None else f"{rec['u_e']:.3g}"
    rates = f"{rec['env_steps_per_s']:.0f} env/s {rec['grad_steps_per_s']:.0f} upd/s"
    return f"{rates} ep={rec['episodes']} succ={succ} u_e={ue}"


def train(config: TrainConfig, out: str | Path, *, resume: bool = False) -> dict[str, Any]:
    """Train (or continue) a run in folder `out`; returns the last metrics record."""
    return Trainer(config, out, resume=resume).run()
