"""Run folders as data for the findings: config, metrics, evaluations, field snapshots, runaway flags.

Field snapshots are the trainer's fields/step-<N>.npz (`flightuq.episodes.fields.save_field` files, with the
step they were taken at as array `step`); an older run without them gets fields from its kept checkpoints
(`field_snapshots`) in the same format.

`load_runs` reads every run folder under a folder (a sweep folder, or any folder of run folders such as an
older study's); `StudyData` sorts them into the paper's design (the four agents alike but for lambda_e, over
seeds), the lambda_e = 1 runs of that design (finding 5) and the rest (the extended grid). Everything
here is plain data, so the findings are pure functions of it and tests build it by hand.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flightuq.agent.runaway import ReturnRange
from flightuq.run_files import (
    CONFIG_FILE,
    DIVERGED_FILE,
    EVALS_FILE,
    FIELDS_DIR,
    METRICS_FILE,
    RUNAWAY_FILE,
    SCENARIO_FILE,
    read_lines,
    read_record,
)
from flightuq.study import runaway_flags
from flightuq.study.runs import MARKER

if TYPE_CHECKING:
    from flightuq.agent.config import TrainConfig

PAPER_LAMBDAS = (0.0, 1e-2, 1e-3, 1e-4)
DIVERGING_LAMBDA = 1.0
# Runs equal in every other setting form one design. Left out: the two settings a design varies (seed, lambda_e),
# every setting `--resume` may change (the config declares them: they do not change what a run learns), and
# the matmul precision ("auto" resolves per CPU: it changes the rounding, not the design).
_VARIED = ("seed", "lambda_e")
_MACHINE = ("matmul_precision",)


def _not_design() -> frozenset[str]:
    from flightuq.agent.config import AgentConfig, TrainConfig

    resumable = {
        f.name
        for cls in (TrainConfig, AgentConfig)
        for f in dataclasses.fields(cls)
        if f.metadata.get("resumable")
    }
    return frozenset({*resumable, *_VARIED, *_MACHINE})


@dataclass(frozen=True)
class FieldSnapshot:
    step: int
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    u_e: np.ndarray
    u_a: np.ndarray

    def mean(self, channel: str = "u_e") -> float:
        return float(np.nanmean(getattr(self, channel)))

    @classmethod
    def load(cls, path: Path) -> FieldSnapshot:
        with np.load(path) as z:
            return cls(int(z["step"]), z["lat_deg"], z["lon_deg"], z["u_e"], z["u_a"])


@dataclass
class RunData:
    key: str
    config: dict[str, Any]
    metrics: list[dict[str, Any]]
    evals: list[dict[str, Any]] = field(default_factory=list)
    fields: dict[int, FieldSnapshot] = field(default_factory=dict)
    scenario: dict[str, Any] | None = None
    folder: Path | None = None
    runaway: dict[str, Any] | None = None
    diverged: dict[str, Any] | None = None
    status: str | None = None  # the sweep's outcome record, where there is one
    final: dict[str, Any] = field(default_factory=dict)  # "kinematic" / "jsbsim" final evaluations

    @property
    def agent(self) -> dict[str, Any]:
        return self.config.get("agent", {})

    @functools.cached_property
    def train_config(self) -> TrainConfig:
        """The run's config read as the trainer reads it: a setting its config.json lacks (a run written
        before the setting existed) is the default it trained with."""
        from flightuq.agent.config import TrainConfig

        return TrainConfig.from_dict(self.config)

    @property
    def lambda_e(self) -> float:
        return self.train_config.agent.lambda_e

    @property
    def seed(self) -> int:
        return self.train_config.agent.seed

    @property
    def schedule(self) -> str:
        return self.train_config.agent.lambda_e_schedule

    @property
    def target_rule(self) -> str:
        return self.train_config.agent.target_rule

    @property
    def total_steps(self) -> int:
        return self.train_config.total_steps

    @property
    def steps_done(self) -> int:
        return int(self.metrics[-1]["step"]) if self.metrics else 0

    @property
    def failed(self) -> bool:
        """Diverged (the NaN guard) or ran away (finite but out of range): the study counts both."""
        return self.diverged is not None or self.runaway is not None

    @property
    def eval_interval(self) -> int:
        return self.train_config.eval_interval

    def nominal_evals(self) -> list[dict[str, Any]]:
        """The periodic evaluations, each with `step` set to the step it was due at (`nominal_step`) and the
        step it was flown at kept as `flown_step`: every seed's evaluations then share their x."""
        return [
            {**rec, "step": nominal_step(rec, self.eval_interval), "flown_step": int(rec["step"])}
            for rec in self.evals
        ]

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(steps, values) of a metric, records without it left out."""
        pairs = [(r["step"], r[name]) for r in self.metrics if r.get(name) is not None]
        if not pairs:
            return np.zeros(0), np.zeros(0)
        steps, values = zip(*pairs, strict=True)
        return np.asarray(steps, dtype=float), np.asarray(values, dtype=float)

    def snapshot(self, step: int) -> FieldSnapshot | None:
        """The field snapshot nearest `step`, if one lies within a log interval (or 2 % of it) of it."""
        if not self.fields:
            return None
        nearest = min(self.fields, key=lambda s: abs(s - step))
        return self.fields[nearest] if abs(nearest - step) <= self.snapshot_tolerance(step) else None

    def snapshot_tolerance(self, step: int) -> int:
        """How far from `step` a snapshot or checkpoint may lie and still stand for it: a log interval, or 2 %
        of the step where that is more."""
        return max(self.train_config.log_interval, int(0.02 * step))

    def design(self) -> str:
        """What the run learns with, but for seed and lambda_e: runs equal in it form one design."""
        config = self.train_config.to_dict()
        left_out = _not_design()
        train = {k: v for k, v in config.items() if k not in left_out and k != "agent"}
        agent = {k: v for k, v in config["agent"].items() if k not in left_out}
        return json.dumps({**train, **agent}, sort_keys=True)

    def returns(self) -> ReturnRange | None:
        """The agent's range of the scenario's returns (`flightuq.agent.runaway`), None without a scenario."""
        return runaway_flags.returns_of(self.scenario, self.train_config.agent.gamma, self.key)


@dataclass
class StudyData:
    """The runs of a study and the field snapshot steps its Figure 3 compares (100/200/300/400 k, scaled)."""

    runs: list[RunData]
    field_steps: tuple[int, ...]

    def __post_init__(self) -> None:
        designs: dict[str, list[RunData]] = {}
        for run in self.runs:
            designs.setdefault(run.design(), []).append(run)
        # The paper's design: the one holding most runs of the paper's four weights.
        scored = sorted(designs.values(), key=lambda rs: -sum(r.lambda_e in PAPER_LAMBDAS for r in rs))
        design = scored[0] if scored and any(r.lambda_e in PAPER_LAMBDAS for r in scored[0]) else []
        self.main = [r for r in design if r.lambda_e in PAPER_LAMBDAS]
        self.lambda_one = [r for r in design if r.lambda_e == DIVERGING_LAMBDA]
        self.extended = [r for r in self.runs if r not in self.main and r not in self.lambda_one]

    def agents(self) -> dict[float, dict[int, RunData]]:
        """lambda_e -> seed -> run, for the paper's design."""
        out: dict[float, dict[int, RunData]] = {}
        for run in sorted(self.main, key=lambda r: (r.lambda_e, r.seed)):
            out.setdefault(run.lambda_e, {})[run.seed] = run
        return out

    def seeds(self) -> list[int]:
        return sorted({r.seed for r in self.main})


def nominal_step(record: dict[str, Any], interval: int) -> int:
    """The step an evaluation record was due at: its `due_step` where the trainer wrote one; for a run
    written before, its `step` floored to the interval. The trainer evaluates at the first step boundary at
    or past each multiple of the interval and a step adds num_envs env steps, so the flown step lies in
    [due, due + num_envs - 1]: with num_envs <= the interval (every shipped config) the floor is the due step
    exactly."""
    if record.get("due_step") is not None:
        return int(record["due_step"])
    step = int(record["step"])
    return step - step % interval if interval > 0 else step


def find_run_folders(root: Path) -> list[Path]:
    """Folders under `root` (or `root` itself) holding a run's config.json, not inside another run."""
    root = Path(root)
    if (root / CONFIG_FILE).is_file() and (root / METRICS_FILE).is_file():
        return [root]
    found = []
    for config in sorted(root.rglob(CONFIG_FILE)):
        folder = config.parent
        if (folder / METRICS_FILE).is_file() and not any(p in found for p in folder.parents):
            found.append(folder)
    return found


def load_run(folder: Path, root: Path | None = None) -> RunData:
    folder = Path(folder)
    key = str(folder.relative_to(root)) if root is not None and folder != root else folder.name
    config = read_record(folder, CONFIG_FILE)
    scenario = read_record(folder, SCENARIO_FILE)
    fields = {}
    for path in sorted((folder / FIELDS_DIR).glob("step-*.npz")):
        snap = FieldSnapshot.load(path)
        fields[snap.step] = snap
    run = RunData(
        key=key,
        config=config,
        metrics=read_lines(folder, METRICS_FILE),
        evals=read_lines(folder, EVALS_FILE),
        fields=fields,
        scenario=scenario,
        folder=folder,
        diverged=read_record(folder, DIVERGED_FILE),
        status=(read_record(folder, MARKER) or {}).get("status"),
    )
    run.runaway = read_record(folder, RUNAWAY_FILE) or runaway_flags.first_runaway(
        run.metrics, run.returns(), float(run.agent.get("lambda_a", 0.0))
    )
    return run


def load_runs(root: Path) -> list[RunData]:
    return [load_run(f, Path(root)) for f in find_run_folders(root)]
