"""Deployment-facing view of a finished (or interrupted) run: act, uncertainty, and the replay buffer."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import load_checkpoint
from flightuq.agent.config import TrainConfig
from flightuq.agent.envs import to_env_action
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.train import BUFFER_FILE, MODEL_FILE, checkpoint_paths
from flightuq.errors import ConfigError


class TrainedAgent:
    """A trained agent loaded from a run folder.

    `act` returns env actions (the env's Box); `uncertainty` takes env actions too and returns (u_e, u_a)
    of the critic ensemble, numpy arrays of shape (B,). `buffer` is the replay buffer saved with the model
    (actions in it are in the agent's [-1, 1] space; `buffer_env_actions()` maps them to the env's)."""

    def __init__(self, agent: EnsembleSAC, metadata: dict[str, Any], buffer_path: Path, source: Path) -> None:
        self.agent = agent
        self.metadata = metadata
        self.config = TrainConfig.from_dict(metadata["config"])
        self.scenario: dict[str, Any] | None = metadata.get("scenario")
        self.step: int = metadata["step"]
        self.source = source
        self.action_low = np.asarray(metadata["action_low"], dtype=np.float32)
        self.action_high = np.asarray(metadata["action_high"], dtype=np.float32)
        self._buffer_path = buffer_path
        self._buffer: ReplayBuffer | None = None

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Env actions for observations of shape (obs_dim,) or (B, obs_dim) (same leading shape back)."""
        obs = np.asarray(obs, dtype=np.float32)
        action = to_env_action(
            self.agent.act(obs, deterministic=deterministic), self.action_low, self.action_high
        )
        return action[0] if obs.ndim == 1 else action

    def to_agent_action(self, env_action: np.ndarray) -> np.ndarray:
        return (
            2.0
            * (np.asarray(env_action, np.float32) - self.action_low)
            / (self.action_high - self.action_low)
            - 1.0
        )

    def uncertainty(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) for a batch of (observation, env action) pairs."""
        return self.agent.uncertainty(obs, self.to_agent_action(action))

    @property
    def buffer(self) -> ReplayBuffer:
        if self._buffer is None:
            self._buffer = ReplayBuffer.load(self._buffer_path)
        return self._buffer

    def buffer_observations(self) -> np.ndarray:
        return self.buffer.stored("observations")

    def buffer_env_actions(self) -> np.ndarray:
        return to_env_action(self.buffer.stored("actions"), self.action_low, self.action_high)


def load_agent(run_dir: str | Path, device: str = "cpu") -> TrainedAgent:
    """The final model of a run, or its newest checkpoint if training did not finish."""
    run_dir = Path(run_dir)
    if (run_dir / MODEL_FILE).is_file() and (run_dir / BUFFER_FILE).is_file():
        model, buffer = run_dir / MODEL_FILE, run_dir / BUFFER_FILE
    else:
        found = checkpoint_paths(run_dir)
        if not found:
            raise ConfigError(f"{run_dir}: not a flightuq run folder (no {MODEL_FILE} and no checkpoints)")
        _, model, buffer = found[0]
    tensors, meta = load_checkpoint(model)
    config = TrainConfig.from_dict(meta["config"])
    config.agent.device = device
    agent = EnsembleSAC(meta["obs_dim"], meta["act_dim"], config.agent)
    agent.load_state_tensors(tensors, with_optimizer=False)
    agent.actor.eval()
    return TrainedAgent(agent, meta, buffer, model)
