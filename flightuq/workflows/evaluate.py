"""Evaluate a trained run: fly its deterministic policy, summarise outcomes and uncertainty, record some."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightuq.arguments import not_a_folder
from flightuq.errors import ConfigError
from flightuq.fileio import atomic_write
from flightuq.workflows.common import check_backend, check_episodes, run_folder
from flightuq.workflows.options import EvaluateOptions


def evaluate(options: EvaluateOptions, say: Callable[[str], None] = print) -> dict[str, Any]:
    """The evaluation summary (also printed as JSON, and written to `options.out` if given).

    The first `record_episodes` of the evaluated episodes are recorded as flown (sub-env i of the vector env
    is seeded seed + i, as a single env seeded so), with the agent's per-decision uncertainty and its fields.
    """
    from flightuq.agent.trained import load_agent
    from flightuq.controllers.agent import AgentController
    from flightuq.episodes.evaluation import evaluated_episodes
    from flightuq.workflows.common import run_scenario
    from flightuq.workflows.fly import record_flown

    check_episodes(options.episodes)
    check_backend(options.backend)
    if options.recording.wanted and options.record_episodes < 1:
        raise ConfigError(f"--record-episodes: must be >= 1, or --no-record (got {options.record_episodes})")
    options.recording.check()
    if not Path(options.run).is_dir():
        raise ConfigError(f"RUN {options.run}: {not_a_folder(Path(options.run))}")
    agent = load_agent(options.run, inference="numpy")  # acting and scoring only: no torch import
    env_id = agent.config.env_id
    if not env_id.startswith("flightuq/"):
        if options.backend == "jsbsim":
            raise ConfigError(f"--backend jsbsim: the run was trained on {env_id}, not a flightuq task")
        if options.scenario is not None:
            raise ConfigError(f"--scenario: the run was trained on {env_id}, which has no scenario")
        scenario = None
    else:
        # The scenario the run trained on (or the one given), checked against what the policy observes.
        scenario = run_scenario(agent, options.scenario)
    result, flown = evaluated_episodes(
        agent.act,
        env_id,
        scenario if scenario is not None else agent.config.scenario,
        options.episodes,
        seed=options.seed,
        backend="jsbsim" if options.backend == "jsbsim" else "vector",
        uncertainty=agent.uncertainty,
    )
    result = {
        "run": str(options.run),
        "step": agent.step,
        "scenario": scenario.name if scenario is not None else None,
        "backend": options.backend,
        **result,
    }
    if options.recording.wanted and scenario is not None:  # a plain Gymnasium env has no track to draw
        folder = run_folder(
            Path(options.run) / "evaluate" / f"{options.backend}-seed{options.seed}", "evaluate"
        )
        controller = AgentController(agent)
        picked = flown[: options.record_episodes]
        recording = record_flown(scenario, controller, picked, folder, options.recording, "evaluate")
        if recording is not None:
            result["recording"] = str(recording)
    text = json.dumps(result, indent=2)
    say(text)
    if options.out is not None:
        atomic_write(options.out, text + "\n")
    return result
