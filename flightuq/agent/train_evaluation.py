"""The trainer's periodic evaluation (`eval_interval`): the deterministic policy over `eval_episodes`
episodes from the evaluation seed, one record of evals.jsonl."""

from __future__ import annotations

from typing import Any

import numpy as np

from flightuq.agent.config import TrainConfig
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.spaces import to_agent_action, to_env_action


def evaluation_record(
    agent: EnsembleSAC,
    cfg: TrainConfig,
    act_low: np.ndarray,
    act_high: np.ndarray,
    step: int,
    train_wall_s: float,
) -> dict[str, Any]:
    """{step, train_wall_s, and `evaluate_policy`'s result} for the agent as it is now."""
    from flightuq.episodes.evaluation import evaluate_policy, evaluation_seed

    result = evaluate_policy(
        lambda obs: to_env_action(agent.act(obs, deterministic=True), act_low, act_high),
        cfg.env_id,
        cfg.scenario,
        cfg.eval_episodes,
        seed=evaluation_seed(cfg.agent.seed),
        # JSBSim: one by one on the single env here (the training workers keep their episodes).
        backend="jsbsim" if cfg.backend == "jsbsim" else "vector",
        uncertainty=agent.uncertainty,
        to_agent_action=lambda env_action: to_agent_action(env_action, act_low, act_high),
    )
    return {"step": step, "train_wall_s": train_wall_s, **result}
