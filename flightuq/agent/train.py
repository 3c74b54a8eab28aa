"""The training loop: a run folder, metrics, periodic checkpoints, resume, the divergence and runaway guards,
and field snapshots.

Run folder layout (`out`):
    config.json          resolved TrainConfig            scenario.json    resolved scenario (flightuq envs)
    metrics.jsonl        one record per log interval     evals.jsonl      periodic evaluations (if enabled)
    checkpoints/step_<N>.safetensors + buffer_<N>.npz    the last `keep_checkpoints` of them
    model.safetensors + buffer.npz                       the final agent and replay buffer
    diverged.json        written when the divergence guard stops training
    runaway.json         the first metrics record flagged as a runaway (`runaway.py`): {step, q_mean, q_low,
                         q_high, lambda_e, u_e, u_e_high, ...}; with stop_on_runaway training stops there
    fields/step-<N>.npz  for each N of field_steps, the policy's heading-averaged u_e/u_a field at the first
                         step >= N (`flightuq.episodes.fields.save_field`; arrays step, target_step too)

parent.json          with --init-from: the run it started from {run, model, model_sha256, step, buffer,
                     buffer_sha256, optimiser} (also in every checkpoint's metadata as "parent")

Every metrics record carries q_mean (the critics' mean mu over the interval's batches), q_low, q_high and
u_e_high (the bounds of `runaway.q_bounds`; None without a scenario) and runaway (the record left them).

Steps are environment transitions (summed over the vector env's aircraft; reset steps of the next-step
autoreset are not transitions and are not stored): one transition is one aircraft's decision, so
env_steps_per_s is decisions/s. learner_wait_share is the interval's share of wall time the learner was
blocked on the env's step; episodes_restarted counts the episodes in flight at a resume that could not
restore the env (JSBSim: an FDM's state in flight cannot be saved), which start again from a reset.

Order of data and updates. Kinematic backend (and any env without step_async/step_wait): step t is collected
and stored, then the gradient steps it earns run, sampling a buffer that holds step t. An env that steps in
workers (the JSBSim vector env) overlaps them: step_async(actions of t), the gradient steps t earns, then
step_wait() and storing t, so those gradient steps sample transitions up to t - 1 only. Everything else is
the same in both: the policy acting at t + 1 has had t's updates, the number of updates, their lambda_e and
the generator's draws are those of the same step.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import math
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import (
    CHECKPOINT_DIR,
    buffer_file,
    checkpoint_file,
    checkpoint_paths,
    final_or_newest,
    load_checkpoint,
    newest_readable,
    save_checkpoint,
)
from flightuq.agent.collector import Collector
from flightuq.agent.config import TrainConfig, resume_conflicts
from flightuq.agent.runaway import RECORD_KEYS, q_bounds, return_range
from flightuq.agent.sac import UPDATE_STATS, Batch, Diverged, EnsembleSAC
from flightuq.agent.schedules import scheduled_value
from flightuq.agent.spaces import check_spaces, make_training_env, to_agent_action, to_env_action
from flightuq.errors import ConfigError, FlightUQError
from flightuq.run_files import (
    BUFFER_FILE,
    CONFIG_FILE,
    DIVERGED_FILE,
    EVALS_FILE,
    FIELDS_DIR,
    METRICS_FILE,
    MODEL_FILE,
    PARENT_FILE,
    RUNAWAY_FILE,
    SCENARIO_FILE,
    append_line,
    field_file,
    keep_lines,
    read_record,
    write_record,
)

OnLog = Callable[[dict[str, Any]], None]
INTERRUPT_NOTE = "Ctrl-C: stopping after this step with a checkpoint (Ctrl-C again to stop at once)"


class TrainingDiverged(FlightUQError):
    """The divergence guard stopped training (the message says what, when, and the last good checkpoint)."""

    exit_code = 3


class TrainingRunaway(TrainingDiverged):
    """`stop_on_runaway` stopped training: the critics left the bounds the scenario allows while finite."""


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


class _LogWindow:
    """One log interval: the sum of the update statistics and where its throughput and wait clocks started."""

    def __init__(
        self,
        step: int,
        updates: int,
        sums: list[float] | None = None,
        n_updates: int = 0,
        wait_s: float = 0.0,
    ) -> None:
        self.sums = np.zeros(len(UPDATE_STATS)) if sums is None else np.array(sums, dtype=float)
        self.n_updates = n_updates
        self.t, self.step, self.updates, self.wait_s = time.perf_counter(), step, updates, wait_s

    def add(self, stats: list[float]) -> None:
        self.sums += stats
        self.n_updates += 1


class Trainer:
    """Owns the env, agent, buffer and run folder of one training run; `run()` trains to total_steps.

    Messages about the run (a skipped checkpoint, a re-seeded generator, a resized buffer) go to `say`.
    `overlap` (None: where the env has step_async/step_wait and is not the kinematic vector env) overlaps the
    gradient steps with the env's step (module docstring)."""

    def __init__(
        self,
        config: TrainConfig,
        out: str | Path,
        *,
        resume: bool = False,
        env: Any = None,
        say: Callable[[str], None] | None = None,
        overlap: bool | None = None,
    ) -> None:
        # "auto" settings are resolved once, so config.json names the backend, the precision and the worker
        # count the run trains with.
        self.config = resolve_workers(config.resolved().validate())
        self.out = Path(out)
        self.say = say or (lambda line: print(line, file=sys.stderr))
        cfg, acfg = self.config, self.config.agent
        configure_runtime(acfg.torch_threads)
        self.scenario = None
        if cfg.env_id.startswith("flightuq/"):
            from flightuq.scenario import load_scenario

            self.scenario = load_scenario(cfg.scenario)
            check_backend_fits(cfg, self.scenario)
        # Everything that can refuse the run (a parent that does not read, an unreachable Ray cluster) comes
        # before the run folder is touched.
        parent = read_parent(Path(cfg.init_from), self.say) if cfg.init_from and not resume else None
        self.env = env if env is not None else make_training_env(cfg)
        try:
            self._build(resume, parent, overlap)
        except BaseException:
            if env is None:  # ours: its workers go too
                self.env.close()
            raise

    def _build(self, resume: bool, parent: _Parent | None, overlap: bool | None) -> None:
        acfg = self.config.agent
        self.num_envs = self.env.num_envs
        self.overlap = supports_overlap(self.env) if overlap is None else overlap
        if self.overlap and not supports_overlap(self.env, kinematic_too=True):
            raise ConfigError(f"overlap: {type(self.env).__name__} has no step_async/step_wait")
        self.obs_dim, self.act_dim, self.act_low, self.act_high = check_spaces(self.env)
        self.agent = EnsembleSAC(self.obs_dim, self.act_dim, acfg)
        self.buffer = ReplayBuffer(acfg.buffer_capacity, self.obs_dim, self.act_dim)
        self.collector = Collector(self.env, self.act_low, self.act_high)
        self.rng = np.random.default_rng(acfg.seed)
        self.update_credit = 0.0
        self.elapsed_s = 0.0  # training wall time, evaluations excluded
        self.window = _LogWindow(0, 0)
        self.last: dict[str, Any] = {}
        self.returns = return_range(self.scenario, acfg.gamma)
        self._observation_names: list[str] | None = None
        if self.scenario is not None:
            from flightuq.task.observation import observation_names

            self._observation_names = observation_names(self.scenario)
        self.runaway: dict[str, Any] | None = None  # the runaway.json record once flagged
        self._env_restored = False
        self.episodes_restarted = 0  # in flight at resumes that could not restore the env
        self.parent: dict[str, Any] | None = None
        if resume:
            self._resume()
        else:
            if parent is not None:
                self._init_from(parent)
            self._create_run_dir()

    def close(self) -> None:
        """Close the env (the JSBSim vector env's worker processes or Ray actors)."""
        self.env.close()

    @property
    def step(self) -> int:
        """Environment transitions so far (summed over the vector env)."""
        return self.collector.step

    @property
    def episodes(self) -> int:
        return self.collector.episodes

    # ----------------------------------------------------------------------------------------------
    # Run folder

    def _create_run_dir(self) -> None:
        if self.out.exists() and not self.out.is_dir():
            raise ConfigError(f"--out {self.out}: is a file; allowed: a folder (new or existing)")
        if (self.out / CONFIG_FILE).exists():
            if not interrupted_start(self.out):
                raise ConfigError(
                    f"--out {self.out}: a run already exists there (use --resume {self.out} or a new --out)"
                )
            # Stopped before its first checkpoint: nothing to resume, nothing lost by starting again.
            self.say(f"{self.out}: a start stopped before its first checkpoint; starting it again")
            for name in (RUNAWAY_FILE, DIVERGED_FILE):
                (self.out / name).unlink(missing_ok=True)
        (self.out / CHECKPOINT_DIR).mkdir(parents=True, exist_ok=True)
        write_record(self.out, CONFIG_FILE, self.config.to_dict())
        if self.scenario is not None:
            write_record(self.out, SCENARIO_FILE, self.scenario.to_dict())
        if self.parent is not None:
            write_record(self.out, PARENT_FILE, self.parent)
        else:
            (self.out / PARENT_FILE).unlink(missing_ok=True)  # left by a start stopped before its checkpoint
        for name in (METRICS_FILE, EVALS_FILE):
            (self.out / name).write_text("")

    def _init_from(self, parent: _Parent) -> None:
        """Start from the parent's weights (and buffer, optimiser where asked), after checking they fit."""
        cfg = self.config
        what = parent.misfit(self.obs_dim, self.act_dim, self._observation_names, cfg)
        if what is not None:
            raise ConfigError(f"--init-from {cfg.init_from}: {what}")
        self.agent.load_weights(parent.tensors, optimiser=cfg.init_optimiser)
        if cfg.init_buffer:
            self.buffer = ReplayBuffer.load(parent.buffer, cfg.agent.buffer_capacity)
        self.parent = {
            "run": str(cfg.init_from),
            "model": str(parent.model),
            "model_sha256": _sha256(parent.model),
            "step": parent.meta["step"],
            "buffer": str(parent.buffer) if cfg.init_buffer else None,
            "buffer_sha256": _sha256(parent.buffer) if cfg.init_buffer else None,
            "transitions_carried": len(self.buffer) if cfg.init_buffer else 0,
            "optimiser": "carried" if cfg.init_optimiser else "fresh",
        }

    def _resume(self) -> None:
        """Continue from the newest checkpoint that reads (one line for each newer one skipped)."""
        if interrupted_start(self.out):
            raise ConfigError(
                f"--resume {self.out}: the run stopped before its first checkpoint, so there is nothing to "
                f"resume; `flightuq train --out {self.out}` (with its options) starts it again"
            )
        step, ckpt, tensors, meta, buffer = newest_readable(
            self.out,
            lambda step, ckpt, buf: (
                step,
                ckpt,
                *load_checkpoint(ckpt),
                ReplayBuffer.load(buf, self.config.agent.buffer_capacity),
            ),
            self.say,
            "--resume",
        )
        saved = TrainConfig.from_dict(meta["config"])
        conflicts = resume_conflicts(saved, self.config)
        if conflicts:
            raise ConfigError(f"--resume {self.out}: {conflicts[0]}")
        note = self.agent.load_state_tensors(tensors)
        if note is not None:
            self.say(f"resume: {note}")
        if buffer.capacity != saved.agent.buffer_capacity:
            self.say(
                f"resume: replay buffer capacity {saved.agent.buffer_capacity} -> {buffer.capacity}, "
                f"holding its newest {len(buffer)} transitions oldest first"
            )
        self.buffer = buffer
        self.update_credit, self.elapsed_s = meta["update_credit"], meta["elapsed_s"]
        self.rng.bit_generator.state = meta["numpy_rng"]
        collector = meta.get("collector") or _collector_meta_v0(meta)
        arrays = {k.split(".", 1)[1]: t.numpy() for k, t in tensors.items() if k.startswith("collector.")}
        self._env_restored = self.collector.load_state(arrays, collector)
        self.episodes_restarted = meta.get("episodes_restarted", 0)
        self.parent = meta.get("parent")
        if not self._env_restored:
            # The episodes in flight: every aircraft but those whose episode had just ended.
            in_flight = (
                int((~arrays["autoreset"].astype(bool)).sum()) if "autoreset" in arrays else self.num_envs
            )
            self.episodes_restarted += in_flight
            self.say(
                f"resume: the state of {type(self.env.unwrapped).__name__} is not in the checkpoint (an FDM's "
                f"state in flight cannot be saved); the {in_flight} episodes in progress at step {step} start "
                "again (metrics: episodes_restarted)"
            )
        window = meta.get("log_window", {})
        self.window = _LogWindow(step, self.agent.updates, window.get("sums"), window.get("n_updates", 0))
        # Records written after the checkpoint describe steps that will be trained again.
        # (A line cut short by a kill mid-write is dropped on reading.)
        for name in (METRICS_FILE, EVALS_FILE):
            keep_lines(self.out, name, lambda record: record["step"] <= step)
        # Likewise a runaway flagged after the checkpoint: the retrained steps flag it again if it recurs.
        record = read_record(self.out, RUNAWAY_FILE)
        if record is not None:
            if record["step"] <= step:
                self.runaway = record
            else:
                (self.out / RUNAWAY_FILE).unlink()
        # The resumed run's config (total_steps may have been extended) is the run's config from now on.
        write_record(self.out, CONFIG_FILE, self.config.to_dict())
        self.resumed_from = ckpt

    def _state(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """(tensors, metadata) of a checkpoint: everything needed to continue this run exactly."""
        arrays, collector = self.collector.state()
        tensors = self.agent.state_tensors()
        tensors.update(
            {f"collector.{k}": torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()}
        )
        meta = {
            "step": self.step,
            "episodes": self.episodes,
            "updates": self.agent.updates,
            "update_credit": self.update_credit,
            "elapsed_s": self.elapsed_s,
            "numpy_rng": self.rng.bit_generator.state,
            "collector": collector,
            "log_window": {"sums": self.window.sums.tolist(), "n_updates": self.window.n_updates},
            "episodes_restarted": self.episodes_restarted,
            "parent": self.parent,
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "action_low": self.act_low.tolist(),
            "action_high": self.act_high.tolist(),
            "scenario": None if self.scenario is None else self.scenario.to_dict(),
            # What the policy observes, by name: a scenario it is flown on later is checked against these.
            "observation_names": self._observation_names,
            "versions": versions(),
        }
        return tensors, meta

    def save_checkpoint(self) -> Path:
        """Buffer first, then the checkpoint that names its step: a kill between the two leaves an unpaired
        buffer file, which `checkpoint_paths` ignores."""
        bad = self.agent.parameters_finite()
        if bad is not None:
            self._diverged(f"parameter {bad} is not finite")
        self.buffer.save(buffer_file(self.out, self.step))
        path = checkpoint_file(self.out, self.step)
        save_checkpoint(path, *self._state())
        for _, old_ckpt, old_buf in checkpoint_paths(self.out)[self.config.keep_checkpoints :]:
            old_ckpt.unlink(missing_ok=True)
            old_buf.unlink(missing_ok=True)
        return path

    def save_final(self) -> None:
        self.buffer.save(self.out / BUFFER_FILE)
        save_checkpoint(self.out / MODEL_FILE, *self._state())

    def _diverged(self, what: str) -> None:
        last = self._last_good()
        record = {"step": self.step, "update": self.agent.updates, "what": what, "last_good_checkpoint": last}
        write_record(self.out, DIVERGED_FILE, record)
        raise TrainingDiverged(
            f"training diverged at step {self.step} (gradient step {self.agent.updates}): {what}; "
            f"last good checkpoint: {last}"
        )

    # ----------------------------------------------------------------------------------------------
    # Training: collect, update, log, evaluate, checkpoint

    def lambda_e(self) -> float:
        return self.lambda_e_at(self.step)

    def lambda_e_at(self, step: int) -> float:
        a = self.config.agent
        return scheduled_value(
            a.lambda_e_schedule, a.lambda_e, step, a.lambda_e_decay_steps, a.lambda_e_step_factor
        )

    def run(self, on_log: OnLog | None = None) -> dict[str, Any]:
        """Train until total_steps; returns the last metrics record with `runaway_step` (the step of the
        first runaway flag, None if none). Raises TrainingDiverged (TrainingRunaway with stop_on_runaway).

        A first Ctrl-C (SIGINT) stops at the end of the current step with a checkpoint written, then raises
        KeyboardInterrupt; a second one raises it at once."""
        self._start()
        try:
            with _InterruptRequest(self.say) as interrupt:
                self._loop(on_log, interrupt)
            self._checkpoint()
            self.save_final()
        finally:
            self._bar.close()
        return {**self.last, "runaway_step": None if self.runaway is None else self.runaway["step"]}

    def _loop(self, on_log: OnLog | None, interrupt: _InterruptRequest) -> None:
        cfg = self.config
        while self.step < cfg.total_steps:
            if self.overlap:  # the gradient steps while the workers step (module docstring)
                n_new = self.collector.collect(self._policy, self.buffer, while_stepping=self._train)
            else:
                n_new = self.collector.collect(self._policy, self.buffer)
                self._train(n_new, self.step)
            self._bar.update(n_new)
            if self._fields_due and self.step >= self._fields_due[0]:
                self._paused(self._write_fields)
            if self.step >= self._next_log or self.step >= cfg.total_steps:
                self._dump_logs(on_log)
            if self.step >= self._next_eval:
                self._timed_evaluation()
            if self.step >= self._next_checkpoint or interrupt.requested:
                self._checkpoint()
            if interrupt.requested:
                raise KeyboardInterrupt

    def _start(self) -> None:
        """Episodes to collect from (unless a resume restored them), the due steps and the clocks."""
        cfg = self.config
        if not self._env_restored:
            # Seeded by the step, so a resume that cannot restore the env is reproducible too.
            self.collector.reset(seed=int(cfg.agent.seed * 1_000_003 + self.step))
        self._next_log = _next_multiple(self.step, cfg.log_interval)
        self._next_checkpoint = _next_multiple(self.step, cfg.checkpoint_interval)
        self._next_eval = _next_multiple(self.step, cfg.eval_interval) if cfg.eval_interval else math.inf
        self._t_start = time.perf_counter() - self.elapsed_s
        self.window.t, self.window.wait_s = time.perf_counter(), self.collector.wait_s
        self._bar = _progress(cfg, self.step)
        # Snapshots already in the folder stay as written; one whose step a resume has passed is not taken.
        self._fields_due = [s for s in cfg.field_steps if not field_file(self.out, s).exists()]
        passed = [s for s in self._fields_due if s <= self.step]
        if passed:
            self.say(
                f"fields: step {', '.join(map(str, passed))} of --field-steps was passed before this resume "
                f"(step {self.step}); not written"
            )
            self._fields_due = [s for s in self._fields_due if s > self.step]

    def _policy(self, obs: np.ndarray) -> np.ndarray:
        """Uniform random actions until learning starts, then the agent's stochastic policy."""
        if self.step < self.config.agent.learning_starts:
            return self.rng.uniform(-1.0, 1.0, (self.num_envs, self.act_dim)).astype(np.float32)
        return self.agent.act(obs)

    def _train(self, n_new: int, step: int) -> None:
        """The gradient steps that `n_new` new transitions earn at the update-to-data ratio; `step` is the
        step count with them (with overlap they are not in the buffer yet)."""
        acfg = self.config.agent
        if step < acfg.learning_starts or len(self.buffer) == 0:
            return
        self.update_credit += n_new * acfg.updates_per_step
        lam_e = self.lambda_e_at(step)
        while self.update_credit >= 1.0:
            batch = Batch.from_numpy(self.buffer.sample(acfg.batch_size, self.rng), self.agent.device)
            try:
                self.window.add(self.agent.update(batch, lam_e, acfg.lambda_a))
            except Diverged as e:
                self._diverged(f"{e.what} (lambda_e = {lam_e:g})")
            self.update_credit -= 1.0

    def _dump_logs(self, on_log: OnLog | None) -> None:
        """One metrics record for the interval just ended, checked for a runaway; a new interval starts."""
        now = time.perf_counter()
        w = self.window
        dt = max(now - w.t, 1e-9)
        self.last = self._record(
            w.sums,
            w.n_updates,
            (self.step - w.step) / dt,
            (self.agent.updates - w.updates) / dt,
            now - self._t_start,
            (self.collector.wait_s - w.wait_s) / dt,
        )
        # The weight at the log boundary that opened this interval: the schedules only decrease, so it is the
        # largest the interval's updates used, and a resume (its window opens at the checkpoint) sees it too.
        opened = max(0, self._next_log - self.config.log_interval)
        verdict = self._check_runaway(self.last, self.lambda_e_at(opened))
        append_line(self.out, METRICS_FILE, self.last)
        if verdict is not None and self.runaway is None:
            self._flag_runaway(self.last, verdict)
        self._bar.set_postfix_str(_postfix(self.last), refresh=False)
        if on_log is not None:
            on_log(self.last)
        if verdict is not None and self.config.stop_on_runaway:
            raise TrainingRunaway(
                f"training ran away at step {self.step} (gradient step {self.agent.updates}): {verdict} "
                f"(lambda_e = {self.last['lambda_e']:g}); last good checkpoint: {self._last_good()}"
            )
        self.window = _LogWindow(self.step, self.agent.updates, wait_s=self.collector.wait_s)
        self._next_log = _next_multiple(self.step, self.config.log_interval)

    def _check_runaway(self, rec: dict[str, Any], lambda_e: float) -> str | None:
        """Put q_low, q_high, u_e_high and runaway into `rec`; the verdict (None: in bounds)."""
        if self.returns is None:
            rec.update(q_low=None, q_high=None, u_e_high=None, runaway=False)
            return None
        bounds = q_bounds(
            self.returns,
            lambda_e=lambda_e,
            lambda_a=self.config.agent.lambda_a,
            u_e=rec["u_e"],
            u_a=rec["u_a"],
            entropy_coef=rec["entropy_coef"],
            log_prob=rec["log_prob"],
        )
        verdict = bounds.verdict(rec["q_mean"], rec["u_e"])
        rec.update(q_low=bounds.q_low, q_high=bounds.q_high, u_e_high=bounds.u_e_high)
        rec["runaway"] = verdict is not None
        return verdict

    def _flag_runaway(self, rec: dict[str, Any], verdict: str) -> None:
        """The first flag: runaway.json and one line."""
        self.runaway = {k: rec[k] for k in RECORD_KEYS}
        self.runaway.update(
            updates=rec["updates"],
            what=verdict,
            stopped=self.config.stop_on_runaway,
            last_good_checkpoint=self._last_good(),
        )
        path = write_record(self.out, RUNAWAY_FILE, self.runaway)
        self.say(f"runaway at step {rec['step']}: {verdict} (lambda_e = {rec['lambda_e']:g}); wrote {path}")

    def _last_good(self) -> str:
        found = checkpoint_paths(self.out)
        return str(found[0][1]) if found else "none (no checkpoint was written yet)"

    def _timed_evaluation(self) -> None:
        """`_evaluate`, with its time counted neither as training wall time nor against throughput."""
        self._paused(lambda: self._evaluate(time.perf_counter() - self._t_start))
        self._next_eval = _next_multiple(self.step, self.config.eval_interval)

    def _paused(self, work: Callable[[], None]) -> None:
        """`work()`, its time counted neither as training wall time nor against throughput."""
        started = time.perf_counter()
        work()
        paused = time.perf_counter() - started
        self._t_start += paused
        self.window.t += paused

    def _write_fields(self) -> None:
        """The field snapshots due at this step: one field, a file for each `field_steps` entry passed."""
        due = [s for s in self._fields_due if s <= self.step]
        self._fields_due = self._fields_due[len(due) :]
        started = time.perf_counter()
        field, evaluator = self._policy_field()
        cfg = self.config
        metadata = {
            "step": self.step,
            "updates": self.agent.updates,
            "lambda_e": self.lambda_e(),
            "scenario": self.scenario.name,
            "env_id": cfg.env_id,
            "grid": list(cfg.field_shape()),
            "headings": cfg.field_headings,
            "evaluator": evaluator,
            "matmul_precision": cfg.agent.matmul_precision,
            "wall_time_s": round(time.perf_counter() - started, 3),
        }
        from flightuq.episodes.fields import save_field

        (self.out / FIELDS_DIR).mkdir(exist_ok=True)
        for target in due:
            save_field(
                field_file(self.out, target),
                field,
                {**metadata, "target_step": target},
                step=np.int64(self.step),
                target_step=np.int64(target),
            )

    def _policy_field(self) -> tuple[Any, str]:
        """(the heading-mean u_e/u_a field of the deterministic policy on the scenario's grid, evaluator).
        Reads the networks only: no generator draws, no gradients, and the modules' modes as they were, so
        a run trains the same with snapshots as without."""
        from flightuq.agent.inference import policy_uncertainty_source
        from flightuq.episodes.fields import policy_field, scenario_grid

        agent, cfg = self.agent, self.config
        modes = [(m, m.training) for m in (agent.actor, agent.critic, agent.target_critic)]
        try:
            source, evaluator = policy_uncertainty_source(agent)
            lat, lon = scenario_grid(self.scenario, *cfg.field_shape())
            with torch.inference_mode():
                field = policy_field(source, self.scenario, lat, lon, headings=cfg.field_headings)
        finally:
            for module, training in modes:
                module.train(training)
        return field, evaluator

    def _checkpoint(self) -> None:
        self.elapsed_s = time.perf_counter() - self._t_start
        self.save_checkpoint()
        self._next_checkpoint = _next_multiple(self.step, self.config.checkpoint_interval)

    def _record(
        self,
        sums: np.ndarray,
        n_updates: int,
        steps_per_s: float,
        updates_per_s: float,
        wall_s: float,
        wait_share: float,
    ) -> dict[str, Any]:
        rec: dict[str, Any] = {"step": self.step, "episodes": self.episodes, "updates": self.agent.updates}
        recent = self.collector.recent
        returns = [r[0] for r in recent]
        rec["return_mean"] = float(np.mean(returns)) if returns else None
        succ = [r[1] for r in recent if not math.isnan(r[1])]
        rec["success_rate"] = float(np.mean(succ)) if succ else None
        det = [r[2] for r in recent if not math.isnan(r[2])]
        rec["detection_rate"] = float(np.mean(det)) if det else None
        # Means over the gradient steps of this interval (the batch means of every update).
        means = sums / n_updates if n_updates else np.full(len(UPDATE_STATS), np.nan)
        rec.update({k: (float(v) if n_updates else None) for k, v in zip(UPDATE_STATS, means, strict=True)})
        rec["lambda_e"] = self.lambda_e()
        rec["lambda_a"] = self.config.agent.lambda_a
        rec["env_steps_per_s"] = steps_per_s
        rec["grad_steps_per_s"] = updates_per_s
        rec["learner_wait_share"] = min(1.0, wait_share)
        rec["wall_s"] = wall_s
        rec["episodes_restarted"] = self.episodes_restarted
        return rec

    def _evaluate(self, train_wall_s: float) -> None:
        from flightuq.episodes.evaluation import evaluate_policy, evaluation_seed

        cfg = self.config
        result = evaluate_policy(
            lambda obs: to_env_action(self.agent.act(obs, deterministic=True), self.act_low, self.act_high),
            cfg.env_id,
            cfg.scenario,
            cfg.eval_episodes,
            seed=evaluation_seed(cfg.agent.seed),
            # JSBSim: one by one on the single env here (the training workers keep their episodes).
            backend="jsbsim" if cfg.backend == "jsbsim" else "vector",
            uncertainty=self.agent.uncertainty,
            to_agent_action=self._to_agent_action,
        )
        result = {"step": self.step, "train_wall_s": train_wall_s, **result}
        append_line(self.out, EVALS_FILE, result)

    def _to_agent_action(self, env_action: np.ndarray) -> np.ndarray:
        return to_agent_action(env_action, self.act_low, self.act_high)


class _InterruptRequest:
    """While entered (in the main thread), a first SIGINT only sets `requested`, so that the loop stops at a
    step boundary with a checkpoint (a checkpoint of a half-done update would not resume exactly); a second
    raises KeyboardInterrupt at once. A SIGINT that was being ignored stays ignored."""

    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.requested = False
        self._installed = False
        self._previous: Any = None  # may itself be None: a handler not installed from Python

    def __enter__(self) -> _InterruptRequest:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.getsignal(signal.SIGINT)
            if self._previous is not signal.SIG_IGN:
                signal.signal(signal.SIGINT, self._handle)
                self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            # getsignal's None (a handler from outside Python) cannot be reinstated: the default then
            signal.signal(signal.SIGINT, signal.SIG_DFL if self._previous is None else self._previous)
            self._installed = False

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        self.say(INTERRUPT_NOTE)


def interrupted_start(out: Path) -> bool:
    """A run folder whose training stopped before its first checkpoint: a config, but no checkpoint and no
    final model (nothing to resume from)."""
    return (out / CONFIG_FILE).is_file() and not checkpoint_paths(out) and not (out / MODEL_FILE).is_file()


def _next_multiple(step: int, interval: int) -> int:
    """The first multiple of `interval` after `step`."""
    return (step // interval + 1) * interval


def _collector_meta_v0(meta: dict[str, Any]) -> dict[str, Any]:
    """The collector counters of a checkpoint written before the collector state was saved."""
    return {"step": meta["step"], "episodes": meta["episodes"], "recent": meta["recent_episodes"]}


def _progress(cfg: TrainConfig, initial: int):
    from tqdm import tqdm

    return tqdm(
        total=cfg.total_steps,
        initial=initial,
        unit="dec",  # a transition is one aircraft's decision
        disable=not cfg.progress,
        mininterval=1.0,
        dynamic_ncols=True,
        smoothing=0.05,
    )


def _postfix(rec: dict[str, Any]) -> str:
    succ = "-" if rec["success_rate"] is None else f"{100 * rec['success_rate']:.0f}%"
    ue = "-" if rec["u_e"] is None else f"{rec['u_e']:.3g}"
    wait = f"wait {100 * rec['learner_wait_share']:.0f}%"
    rates = f"{rec['env_steps_per_s']:.0f} dec/s {rec['grad_steps_per_s']:.0f} upd/s {wait}"
    flag = " RUNAWAY" if rec.get("runaway") else ""
    return f"{rates} ep={rec['episodes']} succ={succ} u_e={ue}{flag}"


def train(config: TrainConfig, out: str | Path, *, resume: bool = False) -> dict[str, Any]:
    """Train (or continue) a run in folder `out`; returns the last metrics record with `runaway_step`."""
    trainer = Trainer(config, out, resume=resume)
    try:
        return trainer.run()
    finally:
        trainer.close()


def resolve_workers(config: TrainConfig) -> TrainConfig:
    """A JSBSim config with `env_workers` None gets the cores this process may use, at most one a aircraft."""
    if config.backend != "jsbsim" or config.env_workers is not None:
        return config
    from flightuq.envs.jsbsim_vector_env import default_workers

    return dataclasses.replace(config, env_workers=default_workers(config.num_envs))


def check_backend_fits(config: TrainConfig, scenario: Any) -> None:
    """Refuse a JSBSim run of a scenario whose task is set by a kinematic-only option."""
    if config.backend == "jsbsim" and scenario.kinematic.turn_model == "uniform":
        raise ConfigError(
            f'--backend jsbsim: scenario {scenario.name} sets kinematic.turn_model = "uniform" (the paper\'s '
            "constant-rate turn, a kinematic-model option; JSBSim's autopilot flies coordinated turns); use "
            '--backend kinematic or a scenario with turn_model = "coordinated"'
        )


def supports_overlap(env: Any, *, kinematic_too: bool = False) -> bool:
    """Whether the env steps asynchronously (step_async/step_wait). The kinematic vector env is excluded
    unless `kinematic_too`: its step is one numpy batch in this process, nothing to overlap with, and its
    runs keep the order they were trained (and tested) in."""
    if not (callable(getattr(env, "step_async", None)) and callable(getattr(env, "step_wait", None))):
        return False
    from flightuq.envs.vector_env import KinematicVectorEnv

    return kinematic_too or not isinstance(env.unwrapped, KinematicVectorEnv)


@dataclasses.dataclass
class _Parent:
    """The run an --init-from starts from: its model file, buffer file, tensors and metadata."""

    model: Path
    buffer: Path
    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]

    def misfit(
        self, obs_dim: int, act_dim: int, observation_names: list[str] | None, config: TrainConfig
    ) -> str | None:
        """Why the parent's weights do not fit this run (None: they do)."""
        meta = self.meta
        if (meta["obs_dim"], meta["act_dim"]) != (obs_dim, act_dim):
            return (
                f"its policy observes {meta['obs_dim']} values and sets {meta['act_dim']} actions; this run's "
                f"env ({config.env_id}, scenario {config.scenario}) has {obs_dim} and {act_dim}"
            )
        theirs = meta.get("observation_names")
        if theirs is not None and observation_names is not None and theirs != observation_names:
            first = next(i for i, (a, b) in enumerate(zip(theirs, observation_names, strict=True)) if a != b)
            return (
                f"its observation {first} is {theirs[first]!r}, this run's scenario observes "
                f"{observation_names[first]!r} there"
            )
        saved = TrainConfig.from_dict(meta["config"]).agent
        mine = config.agent
        if (saved.ensemble_size, tuple(saved.hidden_sizes)) != (mine.ensemble_size, tuple(mine.hidden_sizes)):
            return (
                f"its networks are {saved.ensemble_size} critics of hidden {list(saved.hidden_sizes)}, this run's "
                f"{mine.ensemble_size} of {list(mine.hidden_sizes)} (--ensemble, --hidden)"
            )
        if config.init_optimiser and saved.autotune_entropy != mine.autotune_entropy:
            return (
                "--init-optimiser: one of the two runs tunes the entropy coefficient and the other does not"
            )
        return None


def read_parent(run: Path, say: Callable[[str], None]) -> _Parent:
    """The parent of --init-from RUN (its final model, else its newest checkpoint); ConfigError naming it."""
    from flightuq.arguments import not_a_folder

    if not run.is_dir():
        raise ConfigError(f"--init-from {run}: {not_a_folder(run)}")
    try:
        model, buffer, tensors, meta = final_or_newest(run, say, "--init-from")
    except ConfigError as e:
        message = str(e)
        raise ConfigError(
            message if message.startswith("--init-from") else f"--init-from {message}"
        ) from None
    missing = [k for k in ("obs_dim", "act_dim", "config", "step") if k not in meta]
    if missing:
        raise ConfigError(
            f"--init-from {run}: {model.name} has no {missing[0]} (not a flightuq training run)"
        )
    return _Parent(model, buffer, tensors, meta)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
