"""The trainer's field snapshots: at each `field_steps` entry, the policy's heading-averaged u_e/u_a field on
the scenario's grid, written to fields/step-<N>.npz (`flightuq.episodes.fields.save_field`; arrays step and
target_step too). A snapshot only reads the networks, so a run trains the same with snapshots as without."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flightuq.agent.config import TrainConfig
from flightuq.agent.sac import EnsembleSAC
from flightuq.run_files import FIELDS_DIR, field_file


def write_fields(
    out: Path,
    due: list[int],
    agent: EnsembleSAC,
    scenario: Any,
    cfg: TrainConfig,
    step: int,
    lambda_e: float,
) -> None:
    """One field at `step`, a file for each of the `due` field_steps entries it stands for."""
    started = time.perf_counter()
    field, evaluator = _policy_field(agent, scenario, cfg)
    metadata = {
        "step": step,
        "updates": agent.updates,
        "lambda_e": lambda_e,
        "scenario": scenario.name,
        "env_id": cfg.env_id,
        "grid": list(cfg.field_shape()),
        "headings": cfg.field_headings,
        "evaluator": evaluator,
        "matmul_precision": cfg.agent.matmul_precision,
        "wall_time_s": round(time.perf_counter() - started, 3),
    }
    from flightuq.episodes.fields import save_field

    (out / FIELDS_DIR).mkdir(exist_ok=True)
    for target in due:
        save_field(
            field_file(out, target),
            field,
            {**metadata, "target_step": target},
            step=np.int64(step),
            target_step=np.int64(target),
        )


def _policy_field(agent: EnsembleSAC, scenario: Any, cfg: TrainConfig) -> tuple[Any, str]:
    """(the heading-mean u_e/u_a field of the deterministic policy on the scenario's grid, evaluator).
    Reads the networks only: no generator draws, no gradients, and the modules' modes as they were, so
    a run trains the same with snapshots as without."""
    from flightuq.agent.inference import policy_uncertainty_source
    from flightuq.episodes.fields import policy_field, scenario_grid

    modes = [(m, m.training) for m in (agent.actor, agent.critic, agent.target_critic)]
    try:
        source, evaluator = policy_uncertainty_source(agent)
        lat, lon = scenario_grid(scenario, *cfg.field_shape())
        with torch.inference_mode():
            field = policy_field(source, scenario, lat, lon, headings=cfg.field_headings)
    finally:
        for module, training in modes:
            module.train(training)
    return field, evaluator
