"""Deployment-facing view of a finished (or interrupted) run: act, uncertainty, and the replay buffer.

`load_agent(run)` builds the torch agent; `load_agent(run, inference="numpy")` its forward passes in numpy
(`numpy_networks`), for commands that only act and score decisions and need not import torch.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flightuq.agent.buffer import ReplayBuffer
from flightuq.agent.checkpoint import buffer_file, final_or_newest, load_checkpoint
from flightuq.agent.config import TrainConfig
from flightuq.agent.numpy_networks import NumpyNetworks
from flightuq.agent.spaces import to_agent_action, to_env_action
from flightuq.errors import ConfigError
from flightuq.run_files import BUFFER_FILE

INFERENCE = ("torch", "numpy")


class TrainedAgent:
    """A trained agent loaded from a run folder, for inference.

    `act` returns env actions (the env's Box); `uncertainty` takes env actions too and returns (u_e, u_a)
    of the critic ensemble, numpy arrays of shape (B,); `uncertainty_at` and `uncertainty_gradient` take
    the policy's own deterministic action. `buffer` is the replay buffer saved with the model (actions in it
    are in the agent's [-1, 1] space; `buffer_env_actions()` maps them to the env's). `agent` is the
    `EnsembleSAC`, or its `NumpyNetworks` (deterministic acting and the uncertainties only)."""

    def __init__(self, agent: Any, metadata: dict[str, Any], buffer_path: Path, source: Path) -> None:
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
        return to_agent_action(env_action, self.action_low, self.action_high)

    def uncertainty(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) for a batch of (observation, env action) pairs."""
        return self.agent.uncertainty(obs, self.to_agent_action(action))

    def uncertainty_at(self, obs: np.ndarray, chunk_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) at (s, pi(s)) with the deterministic action, for obs (B, obs_dim): arrays of shape (B,).
        `chunk_size` rows go through the networks at a time, so activation memory is bounded for any B."""
        if isinstance(self.agent, NumpyNetworks):
            return self.agent.uncertainty_at(obs, chunk_size)
        from flightuq.agent.uncertainty import CHUNK_SIZE, policy_uncertainty

        chunk = CHUNK_SIZE if chunk_size is None else chunk_size
        return policy_uncertainty(self.agent.actor, self.agent.critic, obs, chunk)

    def uncertainty_gradient(
        self, obs: np.ndarray, channel: str = "epistemic", chunk_size: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The chosen uncertainty ("epistemic": u_e, "aleatoric": u_a) at (s, pi(s)), shape (B,), and its
        gradient with respect to the observation through both the actor and the critics, (B, obs_dim)."""
        if isinstance(self.agent, NumpyNetworks):
            raise ValueError("uncertainty_gradient needs the torch agent: load_agent(run, inference='torch')")
        from flightuq.agent.uncertainty import CHUNK_SIZE, policy_uncertainty_gradient

        chunk_size = CHUNK_SIZE if chunk_size is None else chunk_size
        return policy_uncertainty_gradient(self.agent.actor, self.agent.critic, obs, channel, chunk_size)

    @property
    def buffer(self) -> ReplayBuffer:
        if self._buffer is None:
            self._buffer = ReplayBuffer.load(self._buffer_path)
        return self._buffer

    def buffer_observations(self) -> np.ndarray:
        return self.buffer.stored("observations")

    def buffer_env_actions(self) -> np.ndarray:
        return to_env_action(self.buffer.stored("actions"), self.action_low, self.action_high)


def load_agent(
    run_dir: str | Path,
    device: str = "cpu",
    say: Callable[[str], None] | None = None,
    *,
    inference: str = "torch",
) -> TrainedAgent:
    """The final model of a run, or its newest readable checkpoint if training did not finish (or the
    checkpoint file `run_dir` names: RUN/model.safetensors, RUN/checkpoints/step_N.safetensors), on `device`
    whatever device it was trained on (inference needs no optimiser or generator state). Which checkpoint
    stood in for a missing final model is said (`say`, default stderr), never silently. `inference="numpy"`
    loads the networks into numpy (no torch import; CPU)."""
    if inference not in INFERENCE:
        raise ConfigError(f"inference {inference!r}: must be one of {', '.join(INFERENCE)}")
    run_dir = Path(run_dir)
    say = say or (lambda line: print(line, file=sys.stderr))
    if run_dir.is_file():
        model, buffer = run_dir, _buffer_beside(run_dir)
        tensors, meta = load_checkpoint(model, inference)
    else:
        model, buffer, tensors, meta = final_or_newest(run_dir, say, arrays=inference)
    config = TrainConfig.from_dict(meta["config"])
    if inference == "numpy":
        networks = NumpyNetworks(tensors, config.agent, meta["obs_dim"], meta["act_dim"])
        return TrainedAgent(networks, meta, buffer, model)
    from flightuq.agent.sac import EnsembleSAC
    from flightuq.agent.train import configure_runtime

    config.agent.device = device
    configure_runtime(config.agent.torch_threads)  # tiny per-decision batches: more threads only contend
    agent = EnsembleSAC(meta["obs_dim"], meta["act_dim"], config.agent, for_training=False)
    agent.load_state_tensors(tensors, for_training=False)
    for module in (agent.actor, agent.critic, agent.target_critic):
        module.eval().requires_grad_(False)
    return TrainedAgent(agent, meta, buffer, model)


def _buffer_beside(model: Path) -> Path:
    """The replay buffer saved with a checkpoint file: RUN/buffer.npz beside RUN/model.safetensors,
    checkpoints/buffer_N.npz beside checkpoints/step_N.safetensors (read only if asked for)."""
    if model.stem.startswith("step_") and model.stem[5:].isdigit():
        return buffer_file(model.parent.parent, int(model.stem[5:]))
    return model.with_name(BUFFER_FILE)
