"""`flightuq train`: train the ensemble distributional SAC agent (or `--resume RUN`).

The configuration options come from the `TrainConfig` / `AgentConfig` fields (`flightuq.agent.options`);
this module adds the run folder, resume and recording options, and prints the outcome.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from flightuq.arguments import OUT_FOLDER, RUN_FOLDER
from flightuq.commands.options import add_recording_options, recording_options
from flightuq.errors import Interrupted

HELP = "train the uncertainty-aware SAC agent"


def register(subparsers: argparse._SubParsersAction) -> None:
    from flightuq.agent.options import add_config_options

    p = subparsers.add_parser(
        "train",
        help=HELP,
        description="Train Soft Actor-Critic with an ensemble of Gaussian distributional critics. The run "
        "folder gets config, metrics.jsonl, checkpoints, the final model and replay buffer.",
    )
    add_config_options(p)
    p.add_argument(
        "--out", type=OUT_FOLDER, default=None, help="run folder (default runs/<scenario>-seed<seed>)"
    )
    p.add_argument(
        "--resume",
        type=RUN_FOLDER,
        default=None,
        metavar="RUN",
        help="continue RUN from its newest readable checkpoint, with its saved config; options given with it "
        "may change the budget, logging, buffer size, device and where the JSBSim workers run (their "
        "episodes in flight start again: an FDM's state cannot be saved)",
    )
    add_recording_options(p, default=False)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Exit codes: 0 trained; 2 bad input, or a run folder that cannot be written; 3 diverged (or ran away
    with --stop-on-runaway); 130 after Ctrl-C and 143 after SIGTERM, each with a checkpoint at the step it
    stopped (`flightuq.agent.train_signals`)."""
    from flightuq.agent.config import nothing_learned
    from flightuq.agent.options import configure
    from flightuq.agent.train import Trainer
    from flightuq.errors import ConfigError

    config, out, resume = configure(args)
    if resume:
        _check_steps_left(config, out, steps_given="total_steps" in vars(args))
    else:
        _check_not_foreign(out)
        why = nothing_learned(config.resolved().validate())  # a bad value is named first
        if why is not None:
            raise ConfigError(why)
    trainer = Trainer(config, out, resume=resume)
    if resume:
        print(f"resuming {out} from {trainer.resumed_from.name} (step {trainer.step})", file=sys.stderr)
    try:
        with _training_stream(args, trainer, out) as on_log:
            last = trainer.run(on_log=on_log)  # TrainingDiverged: exit code 3, via the CLI
    except KeyboardInterrupt as e:
        raise _interrupted(e, trainer.step, out) from None
    finally:
        trainer.close()
    succ = last.get("success_rate")
    print(
        f"trained {trainer.step} steps in {trainer.elapsed_s:.0f} s: {trainer.episodes} episodes, "
        f"success rate (last 100) {'-' if succ is None else f'{100 * succ:.0f} %'}; model in {out}"
        + (
            ""
            if last.get("runaway_step") is None
            else f"; RUNAWAY from step {last['runaway_step']} (runaway.json)"
        )
    )
    return 0


def _interrupted(e: KeyboardInterrupt, step: int, out: Path) -> Interrupted:
    """Ctrl-C: exit 130; SIGTERM: 143 (128 + the signal's number, as a shell reports a job it ended)."""
    import signal

    terminated = getattr(e, "signum", None) == signal.SIGTERM
    error = Interrupted(
        f"{'terminated (SIGTERM)' if terminated else 'interrupted'} at step {step}; {_how_to_continue(out)}"
    )
    if terminated:
        error.exit_code = 128 + signal.SIGTERM
    return error


def _check_not_foreign(out: Path) -> None:
    """A new run goes into a new or empty folder, a run folder of ours (refused there if the run exists), or
    one holding only files a run writes: not into a folder of other files."""
    from flightuq.agent.train_folder import foreign_entries
    from flightuq.errors import ConfigError

    foreign = foreign_entries(out)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise ConfigError(
            f"--out {out}: not a flightuq run folder (it holds {shown}); allowed: a new or empty folder, or "
            "a run's folder (--resume RUN to continue it)"
        )


def _check_steps_left(config: Any, out: Path, *, steps_given: bool) -> None:
    """A finished run resumed with --steps at or below the steps it has done would "train" nothing and
    rewrite its model and checkpoint: refused before the folder changes. (A run killed between its last
    checkpoint and its final model, no model file yet, goes on: the resume writes the model.) A setting a
    resume may not change is the first thing to say, as the trainer would."""
    from flightuq.agent.config import resume_conflicts
    from flightuq.agent.options import read_config
    from flightuq.errors import ConfigError
    from flightuq.run_files import CONFIG_FILE, MODEL_FILE

    conflicts = resume_conflicts(read_config(out / CONFIG_FILE), config)
    if conflicts:
        raise ConfigError(f"--resume {out}: {conflicts[0]}")
    done = _saved_step(out / MODEL_FILE)
    if done is not None and done >= config.total_steps:
        what = f"--steps {config.total_steps}" if steps_given else f"--resume {out}"
        raise ConfigError(
            f"{what}: {out} has trained {done} steps already (a finished run); give --steps above {done} "
            "to train it further"
        )


def _saved_step(model: Path) -> int | None:
    """The step in a checkpoint's metadata, without loading its tensors; None if there is none or it does
    not read (the resume then says why)."""
    from flightuq.agent.checkpoint import read_metadata

    try:
        return int(read_metadata(model)["step"])
    except (ValueError, KeyError, TypeError):  # ConfigError is a ValueError
        return None


def _how_to_continue(out: Path) -> str:
    from flightuq.agent.checkpoint import checkpoint_paths

    found = checkpoint_paths(out)
    if not found:
        return f"no checkpoint was written yet: `flightuq train --out {out}` (with the same options) starts again"
    return f"`flightuq train --resume {out}` continues from its checkpoint at step {found[0][0]}"


@contextlib.contextmanager
def _training_stream(args: argparse.Namespace, trainer: Any, out: Path) -> Iterator[Any]:
    """With --record / --rerun-connect / --rerun-spawn: the trainer's metrics and its --field-steps snapshots
    go to Rerun."""
    if not (args.record or args.rerun_connect is not None or args.rerun_spawn):
        yield None
        return
    from flightuq.recording import TrainingRecorder
    from flightuq.recording.training_stream import TrainingStream
    from flightuq.run_files import FIELDS_DIR, TRAINING_RECORDING

    recorder = TrainingRecorder(
        out / TRAINING_RECORDING if args.record else None,
        recording_id=f"train-{out.name}-step{trainer.step}",
        scenario=trainer.scenario,
        connect=recording_options(args).connect_url(),
        spawn=args.rerun_spawn,
    )
    try:
        yield TrainingStream(recorder, out / FIELDS_DIR)
    finally:
        recorder.close()
