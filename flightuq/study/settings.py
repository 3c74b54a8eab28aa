"""The [study] table of a study config: what `flightuq reproduce` measures on the sweep's runs.

field_steps      the Figure 3 snapshots (the first two are finding 2's and 3's 100 k and 200 k)
eval_episodes    final evaluation of every agent on the kinematic backend
jsbsim_episodes  the same agents on JSBSim (the same starts are flown kinematic too, for the gap)
jsbsim_runs      "main" (the paper's four agents over seeds) or "all" final agents on JSBSim
deploy_episodes  finding 6: monitored episodes of each seed's Agent-3
eval_seed        the evaluations' first episode seed
description      a paragraph the report opens with (what this scale is, and is not)
seeds, replicates, replicate_group   the seed axis and the control's replicates (`seed_axis`)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightuq.errors import ConfigError
from flightuq.study.seed_axis import seed_settings

PAPER_FIELD_STEPS = (100_000, 200_000, 300_000, 400_000)
JSBSIM_RUNS = ("main", "all")


@dataclass(frozen=True)
class StudySettings:
    field_steps: tuple[int, ...] = PAPER_FIELD_STEPS
    eval_episodes: int = 100
    jsbsim_episodes: int = 10
    jsbsim_runs: str = "main"
    deploy_episodes: int = 5
    eval_seed: int = 20_000
    description: str = ""
    seeds: int | None = None  # the seed axis (flightuq/study/seed_axis.py reads and checks these three)
    replicates: int = 0
    replicate_group: str | None = None

    @classmethod
    def from_table(cls, table: dict[str, Any], source: Path | str) -> StudySettings:
        names = {f.name for f in dataclasses.fields(cls)}
        for key in table:
            if key not in names:
                raise ConfigError(f"{source}: study.{key}: unknown key; allowed: {', '.join(sorted(names))}")
        seed_settings(table, source)
        values = dict(table)
        if "field_steps" in values:
            steps = values["field_steps"]
            if not isinstance(steps, list) or len(steps) < 2 or not all(_count(s, 1) for s in steps):
                raise ConfigError(f"{source}: study.field_steps: must be a list of >= 2 positive env steps")
            values["field_steps"] = tuple(sorted(steps))
        for key in ("eval_episodes", "jsbsim_episodes", "deploy_episodes", "eval_seed"):
            minimum = 1 if key == "eval_episodes" else 0
            if key in values and not _count(values[key], minimum):
                raise ConfigError(
                    f"{source}: study.{key}: must be an integer >= {minimum} (got {values[key]!r})"
                )
        if not isinstance(values.get("description", ""), str):
            raise ConfigError(f"{source}: study.description: must be a string")
        if values.get("jsbsim_runs", "main") not in JSBSIM_RUNS:
            raise ConfigError(f"{source}: study.jsbsim_runs: must be one of {', '.join(JSBSIM_RUNS)}")
        return cls(**values)


def _count(value: Any, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum
