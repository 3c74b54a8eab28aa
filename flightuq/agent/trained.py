"""Deployment-facing view of a finished (or interrupted) run: act, uncertainty, and the replay buffer.

`load_agent(run)` builds the torch agent; `load_agent(run, inference="numpy")` only its inference on numpy
(`agent.inference.PolicyInference`), for commands that only act and score decisions and need not import
torch. Either way acting deterministically and every uncertainty go through a `PolicyInference`.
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
from flightuq.agent.inference import PolicyInference
from flightuq.agent.spaces import to_agent_action, to_env_action
from flightuq.errors import ConfigError
from flightuq.run_files import BUFFER_FILE

INFERENCE = ("torch", "numpy")


class TrainedAgent:
    """A trained agent loaded from a run folder, for inference.

    `act` returns env actions (the env's Box); `uncertainty` takes env actions too and returns (u_e, u_a)
    of the critic ensemble, numpy arrays of shape (B,); `uncertainty_at`, `policy_and_uncertainty` and
    `uncertainty_gradient` take the policy's own deterministic action. `buffer` is the replay buffer saved
    with the model (actions in it are in the agent's [-1, 1] space; `buffer_env_actions()` maps them to the
    env's). `agent` is the `EnsembleSAC`, or (numpy) its `PolicyInference` alone; `inference` is the
    `PolicyInference` every deterministic action and uncertainty goes through (on torch built on first use
    from the networks as they are then, in the run's matmul precision)."""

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
        self._inference = agent if isinstance(agent, PolicyInference) else None

    @property
    def inference(self) -> PolicyInference:
        if self._inference is None:
            self._inference = PolicyInference.of_sac(self.agent)
        return self._inference

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Env actions for observations of shape (obs_dim,) or (B, obs_dim) (same leading shape back);
        `deterministic=False` samples with the torch agent's generator."""
        obs = np.asarray(obs, dtype=np.float32)
        if deterministic or isinstance(self.agent, PolicyInference):
            action = self.inference.act(obs, deterministic)
        else:
            action = self.agent.act(obs, deterministic=False)
        action = to_env_action(action, self.action_low, self.action_high)
        return action[0] if obs.ndim == 1 else action

    def to_agent_action(self, env_action: np.ndarray) -> np.ndarray:
        return to_agent_action(env_action, self.action_low, self.action_high)

    def uncertainty(self, obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) for a batch of (observation, env action) pairs."""
        return self.inference.uncertainty(obs, self.to_agent_action(action))

    def uncertainty_at(self, obs: np.ndarray, chunk_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(u_e, u_a) at (s, pi(s)) with the deterministic action, for obs (B, obs_dim): arrays of shape (B,).
        `chunk_size` rows go through the networks at a time, so activation memory is bounded for any B."""
        return self.inference.uncertainty_at(obs, chunk_size)

    def policy_and_uncertainty(
        self, obs: np.ndarray, chunk_size: int | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(deterministic env actions (B, act_dim), u_e (B,), u_a (B,)) at (s, pi(s)) in one forward."""
        action, u_e, u_a = self.inference.policy_and_uncertainty(obs, chunk_size)
        return to_env_action(action, self.action_low, self.action_high), u_e, u_a

    def uncertainty_gradient(
        self, obs: np.ndarray, channel: str = "epistemic", chunk_size: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The chosen uncertainty ("epistemic": u_e, "aleatoric": u_a) at (s, pi(s)), shape (B,), and its
        gradient with respect to the observation through both the actor and the critics, (B, obs_dim)
        (autograd through the torch modules)."""
        if isinstance(self.agent, PolicyInference):
            raise ValueError("uncertainty_gradient needs the torch agent: load_agent(run, inference='torch')")
        from flightuq.agent.uncertainty import policy_uncertainty_gradient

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
        try:
            networks = PolicyInference.from_tensors(tensors, meta["obs_dim"], meta["act_dim"], config.agent)
        except ConfigError as e:
            raise ConfigError(f"{model}: {e}") from None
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
