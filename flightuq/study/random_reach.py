"""How often uniform random actions reach an exploration task's goal line: the floor the study's agents
are compared with (the trainer flies such actions for its first `learning_starts` steps)."""

from __future__ import annotations


def random_reach(scenario: str, episodes: int, seed: int = 0) -> dict[str, float]:
    """How often uniform random actions (a fresh draw each decision, what the trainer flies for its first
    `learning_starts` steps) reach the goal line: rates of the outcomes and the mean decisions, kinematic."""
    import numpy as np

    from flightuq.controllers.base import FunctionController
    from flightuq.episodes.batched import fly_batch
    from flightuq.registration import KINEMATIC_ID, make_vector_env
    from flightuq.scenario import load_scenario

    rng = np.random.default_rng(seed)
    policy = FunctionController(lambda obs: rng.uniform(-1.0, 1.0, size=(len(obs), 1)), name="random")
    env = make_vector_env(KINEMATIC_ID, episodes, load_scenario(scenario))
    try:
        flown = fly_batch(env, policy, seed=seed)
    finally:
        env.close()
    outcomes = [e.outcome for e in flown]
    return {
        "episodes": episodes,
        "success": outcomes.count("success") / episodes,
        "detected": outcomes.count("detected") / episodes,
        "truncated": outcomes.count("truncated") / episodes,
        "mean_decisions": float(np.mean([e.decisions for e in flown])),
    }
