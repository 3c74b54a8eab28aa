"""The training loop: `Trainer` owns one run's env, agent, replay buffer and run folder, and `run()` trains
to total_steps with periodic metrics, evaluations, checkpoints and field snapshots, the divergence and
runaway guards, and a stop at a step boundary on Ctrl-C or SIGTERM. Each job besides the loop has its
module: the run folder and its lock (`train_folder`), writing checkpoints (`train_state`), --init-from
(`train_parent`), metrics and the progress bar (`train_metrics`), evaluations (`train_evaluation`), field
snapshots (`train_snapshots`), signals (`train_signals`), the runaway check (`train_guards`). The files are
named in `flightuq.run_files`.

Run folder (`out`): config.json, scenario.json (flightuq envs), metrics.jsonl (one record per log
interval, `train_metrics`), evals.jsonl, checkpoints/step_<N>.safetensors + buffer_<N>.npz (the last
`keep_checkpoints`), model.safetensors + buffer.npz (the final agent and buffer), diverged.json (the
divergence guard stopped training), runaway.json (the first metrics record flagged as a runaway,
`runaway.py`: {step, q_mean, q_low, q_high, lambda_e, u_e, u_e_high, ...}; with stop_on_runaway training
stops there), fields/step-<N>.npz (`train_snapshots`), parent.json (with --init-from: {run, model,
model_sha256, step, buffer, buffer_sha256, optimiser}, also in every checkpoint's metadata as "parent"),
train.lock (held while a trainer writes there).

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
import math
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import checkpoint_paths, load_checkpoint, newest_readable
from flightuq.agent.collector import Collector
from flightuq.agent.config import TrainConfig, resume_conflicts
from flightuq.agent.runaway import return_range
from flightuq.agent.sac import Batch, Diverged, EnsembleSAC
from flightuq.agent.schedules import scheduled_value
from flightuq.agent.spaces import check_spaces, make_training_env
from flightuq.agent.train_evaluation import evaluation_record
from flightuq.agent.train_folder import (
    cut_back_to,
    interrupted_start,
    open_run_folder,
    remove_if_only_lock,
    start_run_folder,
)
from flightuq.agent.train_guards import check_runaway, runaway_record
from flightuq.agent.train_metrics import LogWindow, interval_rates, metrics_record, postfix, progress_bar
from flightuq.agent.train_parent import Parent, read_parent
from flightuq.agent.train_signals import StopRequest
from flightuq.agent.train_snapshots import write_fields
from flightuq.agent.train_state import last_good, write_checkpoint, write_final
from flightuq.errors import ConfigError, FlightUQError
from flightuq.fileio import WRITE_ERRNOS
from flightuq.run_files import (
    CONFIG_FILE,
    DIVERGED_FILE,
    EVALS_FILE,
    METRICS_FILE,
    RUNAWAY_FILE,
    append_line,
    field_file,
    write_record,
)

OnLog = Callable[[dict[str, Any]], None]


class TrainingDiverged(FlightUQError):
    """The divergence guard stopped training (the message says what, when, and the last good checkpoint)."""

    exit_code = 3


class TrainingRunaway(TrainingDiverged):
    """`stop_on_runaway` stopped training: the critics left the bounds the scenario allows while finite."""


class TrainingWriteFailed(FlightUQError):
    """The run folder could not be written (a full disk): the message names the last good checkpoint."""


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


class Trainer:
    """Owns the env, agent, buffer and run folder of one training run; `run()` trains to total_steps.

    Messages about the run (a skipped checkpoint, a re-seeded generator, a resized buffer) go to `say`.
    `overlap` (None: where the env has step_async/step_wait and is not the kinematic vector env) overlaps the
    gradient steps with the env's step (module docstring). `clock` times throughput and waits (tests give
    one that advances by known durations). The run folder is locked from here until `run()` ends or
    `close()`: a second trainer on it is refused."""

    def __init__(
        self,
        config: TrainConfig,
        out: str | Path,
        *,
        resume: bool = False,
        env: Any = None,
        say: Callable[[str], None] | None = None,
        overlap: bool | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        # "auto" settings are resolved once, so config.json names the backend, the precision and the worker
        # count the run trains with.
        self.config = resolve_workers(config.resolved().validate())
        self.out = Path(out)
        self.say = say or (lambda line: print(line, file=sys.stderr))
        self.clock = clock
        cfg = self.config
        configure_runtime(cfg.agent.torch_threads)
        self.scenario = None
        if cfg.env_id.startswith("flightuq/"):
            from flightuq.scenario import load_scenario

            self.scenario = load_scenario(cfg.scenario)
            check_backend_fits(cfg, self.scenario)
        # Everything that can refuse the run (a parent that does not read, a folder another run holds, an
        # unreachable Ray cluster) comes before the run folder is written.
        parent = read_parent(Path(cfg.init_from), self.say) if cfg.init_from and not resume else None
        self._lock, made = open_run_folder(self.out, resume=resume)
        try:
            self.env = env if env is not None else make_training_env(cfg)
            try:
                self._build(resume, parent, overlap)
            except BaseException:
                if env is None:  # ours: its workers go too
                    self.env.close()
                raise
        except BaseException as e:
            self._lock.release()
            if made:
                remove_if_only_lock(self.out)
            if isinstance(e, OSError) and e.errno in WRITE_ERRNOS:
                raise self._write_failed(e, "while starting") from None
            raise

    def _build(self, resume: bool, parent: Parent | None, overlap: bool | None) -> None:
        acfg = self.config.agent
        self.num_envs = self.env.num_envs
        self.overlap = supports_overlap(self.env) if overlap is None else overlap
        if self.overlap and not supports_overlap(self.env, kinematic_too=True):
            raise ConfigError(f"overlap: {type(self.env).__name__} has no step_async/step_wait")
        self.obs_dim, self.act_dim, self.act_low, self.act_high = check_spaces(self.env)
        self.agent = EnsembleSAC(self.obs_dim, self.act_dim, acfg)
        self.buffer = ReplayBuffer(acfg.buffer_capacity, self.obs_dim, self.act_dim)
        self.collector = Collector(self.env, self.act_low, self.act_high, clock=self.clock)
        self.rng = np.random.default_rng(acfg.seed)
        self.update_credit = 0.0
        self.elapsed_s = 0.0  # training wall time, evaluations excluded
        self.window = LogWindow(0, 0, t=self.clock())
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
            start_run_folder(
                self.out,
                self.config.to_dict(),
                None if self.scenario is None else self.scenario.to_dict(),
                self.parent,
                self.say,
            )

    def close(self) -> None:
        """Close the env (the JSBSim vector env's worker processes or Ray actors) and unlock the folder."""
        self._lock.release()
        self.env.close()

    @property
    def step(self) -> int:
        """Environment transitions so far (summed over the vector env)."""
        return self.collector.step

    @property
    def episodes(self) -> int:
        return self.collector.episodes

    # ----------------------------------------------------------------------------------------------
    # Starting: from a parent's weights, or from this run's newest checkpoint

    def _init_from(self, parent: Parent) -> None:
        """Start from the parent's weights (and buffer, optimiser where asked), after checking they fit."""
        cfg = self.config
        what = parent.misfit(self.obs_dim, self.act_dim, self._observation_names, cfg)
        if what is not None:
            raise ConfigError(f"--init-from {cfg.init_from}: {what}")
        self.agent.load_weights(parent.tensors, optimiser=cfg.init_optimiser)
        if cfg.init_buffer:
            self.buffer = ReplayBuffer.load(parent.buffer, cfg.agent.buffer_capacity)
        self.parent = parent.record(cfg, len(self.buffer) if cfg.init_buffer else 0)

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
        self.window = LogWindow(
            step, self.agent.updates, window.get("sums"), window.get("n_updates", 0), t=self.clock()
        )
        self.runaway = cut_back_to(self.out, step)
        # The resumed run's config (total_steps may have been extended) is the run's config from now on.
        write_record(self.out, CONFIG_FILE, self.config.to_dict())
        self.resumed_from = ckpt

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
        first runaway flag, None if none). Raises TrainingDiverged (TrainingRunaway with stop_on_runaway),
        TrainingWriteFailed where the run folder cannot be written (a full disk).

        A first Ctrl-C (SIGINT) or SIGTERM stops at the end of the current step with a checkpoint written,
        then raises `train_signals.Stopped` (a KeyboardInterrupt); a second one raises it at once."""
        self._start()
        try:
            with StopRequest(self.say) as stop:
                self._loop(on_log, stop)
            self._checkpoint()
            self.save_final()
        except OSError as e:
            if e.errno not in WRITE_ERRNOS:
                raise
            raise self._write_failed(e, f"at step {self.step}") from None
        finally:
            self._bar.close()
            self._lock.release()
        return {**self.last, "runaway_step": None if self.runaway is None else self.runaway["step"]}

    def _start(self) -> None:
        """Episodes to collect from (unless a resume restored them), the due steps and the clocks."""
        cfg = self.config
        if not self._env_restored:
            # Seeded by the step, so a resume that cannot restore the env is reproducible too.
            self.collector.reset(seed=int(cfg.agent.seed * 1_000_003 + self.step))
        self._next_log = _next_multiple(self.step, cfg.log_interval)
        self._next_checkpoint = _next_multiple(self.step, cfg.checkpoint_interval)
        self._next_eval = _next_multiple(self.step, cfg.eval_interval) if cfg.eval_interval else math.inf
        self._t_start = self.clock() - self.elapsed_s
        self.window.t, self.window.wait_s = self.clock(), self.collector.wait_s
        self._bar = progress_bar(cfg.total_steps, self.step, cfg.progress)
        # Snapshots already in the folder stay as written; one whose step a resume has passed is not taken.
        self._fields_due = [s for s in cfg.field_steps if not field_file(self.out, s).exists()]
        passed = [s for s in self._fields_due if s <= self.step]
        if passed:
            self.say(
                f"fields: step {', '.join(map(str, passed))} of --field-steps was passed before this resume "
                f"(step {self.step}); not written"
            )
            self._fields_due = [s for s in self._fields_due if s > self.step]

    def _loop(self, on_log: OnLog | None, stop: StopRequest) -> None:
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
                self._paused(self._evaluate)
                self._next_eval = _next_multiple(self.step, cfg.eval_interval)
            if self.step >= self._next_checkpoint or stop.requested:
                self._checkpoint()
            if stop.requested:
                stop.stop()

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

    def _paused(self, work: Callable[[], None]) -> None:
        """`work()`, its time counted neither as training wall time nor against throughput."""
        started = self.clock()
        work()
        paused = self.clock() - started
        self._t_start += paused
        self.window.t += paused

    # ----------------------------------------------------------------------------------------------
    # Metrics and the guards

    def _dump_logs(self, on_log: OnLog | None) -> None:
        """One metrics record for the interval just ended, checked for a runaway; a new interval starts."""
        now = self.clock()
        self.last = metrics_record(
            {"step": self.step, "episodes": self.episodes, "updates": self.agent.updates},
            self.collector.recent,
            self.window,
            {"lambda_e": self.lambda_e(), "lambda_a": self.config.agent.lambda_a},
            interval_rates(self.window, self.step, self.agent.updates, self.collector.wait_s, now),
            now - self._t_start,
            self.episodes_restarted,
        )
        # The weight at the log boundary that opened this interval: the schedules only decrease, so it is the
        # largest the interval's updates used, and a resume (its window opens at the checkpoint) sees it too.
        opened = max(0, self._next_log - self.config.log_interval)
        verdict = check_runaway(self.returns, self.last, self.lambda_e_at(opened), self.config.agent.lambda_a)
        append_line(self.out, METRICS_FILE, self.last)
        if verdict is not None and self.runaway is None:
            self._flag_runaway(self.last, verdict)
        self._bar.set_postfix_str(postfix(self.last), refresh=False)
        if on_log is not None:
            on_log(self.last)
        if verdict is not None and self.config.stop_on_runaway:
            raise TrainingRunaway(
                f"training ran away at step {self.step} (gradient step {self.agent.updates}): {verdict} "
                f"(lambda_e = {self.last['lambda_e']:g}); last good checkpoint: {last_good(self.out)}"
            )
        self.window = LogWindow(self.step, self.agent.updates, wait_s=self.collector.wait_s, t=self.clock())
        self._next_log = _next_multiple(self.step, self.config.log_interval)

    def _flag_runaway(self, rec: dict[str, Any], verdict: str) -> None:
        """The first flag: runaway.json and one line."""
        self.runaway = runaway_record(rec, verdict, self.config.stop_on_runaway, last_good(self.out))
        path = write_record(self.out, RUNAWAY_FILE, self.runaway)
        self.say(f"runaway at step {rec['step']}: {verdict} (lambda_e = {rec['lambda_e']:g}); wrote {path}")

    def _diverged(self, what: str) -> None:
        last = last_good(self.out)
        record = {"step": self.step, "update": self.agent.updates, "what": what, "last_good_checkpoint": last}
        write_record(self.out, DIVERGED_FILE, record)
        raise TrainingDiverged(
            f"training diverged at step {self.step} (gradient step {self.agent.updates}): {what}; "
            f"last good checkpoint: {last}"
        )

    def _write_failed(self, e: OSError, when: str) -> TrainingWriteFailed:
        found = checkpoint_paths(self.out)
        how = (
            f"last good checkpoint: step {found[0][0]}; once there is space, `flightuq train --resume "
            f"{self.out}` continues from it"
            if found
            else f"no checkpoint was written yet; once there is space, `flightuq train --out {self.out}` "
            "(with the same options) starts again"
        )
        return TrainingWriteFailed(
            f"--out {self.out}: cannot write ({e.strerror or e}) {when}; training stopped; {how}"
        )

    # ----------------------------------------------------------------------------------------------
    # Evaluations, field snapshots, checkpoints

    def _evaluate(self) -> None:
        train_wall_s = self.clock() - self._t_start
        record = evaluation_record(
            self.agent, self.config, self.act_low, self.act_high, self.step, train_wall_s
        )
        # due_step: the multiple of eval_interval this evaluation was due at (a vector env passes it by up to
        # num_envs - 1 steps), so every seed's evaluations line up at the same nominal steps.
        append_line(self.out, EVALS_FILE, {"step": self.step, "due_step": self._next_eval, **record})

    def _write_fields(self) -> None:
        """The field snapshots due at this step: one field, a file for each `field_steps` entry passed."""
        due = [s for s in self._fields_due if s <= self.step]
        self._fields_due = self._fields_due[len(due) :]
        write_fields(self.out, due, self.agent, self.scenario, self.config, self.step, self.lambda_e())

    def _checkpoint(self) -> None:
        self.elapsed_s = self.clock() - self._t_start
        self.save_checkpoint()
        self._next_checkpoint = _next_multiple(self.step, self.config.checkpoint_interval)

    def save_checkpoint(self) -> Path:
        """This step's checkpoint (`train_state.write_checkpoint`), after the parameters are checked finite."""
        bad = self.agent.parameters_finite()
        if bad is not None:
            self._diverged(f"parameter {bad} is not finite")
        return write_checkpoint(self.out, self.step, self.buffer, self._state(), self.config.keep_checkpoints)

    def save_final(self) -> None:
        write_final(self.out, self.buffer, self._state())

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
            "log_window": self.window.state(),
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


def _next_multiple(step: int, interval: int) -> int:
    """The first multiple of `interval` after `step`."""
    return (step // interval + 1) * interval


def _collector_meta_v0(meta: dict[str, Any]) -> dict[str, Any]:
    """The collector counters of a checkpoint written before the collector state was saved."""
    return {"step": meta["step"], "episodes": meta["episodes"], "recent": meta["recent_episodes"]}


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
