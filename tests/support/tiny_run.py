"""The tiny trained run the deployment tests fly: 3 critics of 32 x 32, 600 steps (seconds to train)."""

from __future__ import annotations

from pathlib import Path

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.train import Trainer


def train_tiny_run(out: Path) -> Path:
    """Train the tiny run into `out` (made) and return it."""
    agent = AgentConfig(ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=200)
    Trainer(
        TrainConfig(num_envs=4, total_steps=600, checkpoint_interval=600, progress=False, agent=agent), out
    ).run()
    return out
