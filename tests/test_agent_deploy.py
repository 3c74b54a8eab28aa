"""The deployment API of a trained run: acting and uncertainty against formulas computed from the saved
weights, u_e/u_a at the policy's own action (chunked), its gradient against central differences, and loading
for inference whatever device the run trained on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flightuq.agent import load_agent
from flightuq.agent.checkpoint import load_checkpoint, save_checkpoint
from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.train import Trainer
from flightuq.agent.uncertainty import from_members
from flightuq.errors import ConfigError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "deploy"
    agent = AgentConfig(
        ensemble_size=3, hidden_sizes=(32, 32), batch_size=32, learning_starts=200, matmul_precision="float32"
    )
    Trainer(
        TrainConfig(num_envs=4, total_steps=600, checkpoint_interval=600, progress=False, agent=agent), out
    ).run()
    return out


def saved_networks(run: Path):
    """The actor's and the critics' weights as float64 numpy arrays, read from the model file."""
    tensors, _ = load_checkpoint(run / "model.safetensors")
    t = {k: v.double().numpy() for k, v in tensors.items() if v.is_floating_point()}
    actor = [(t[f"actor.hidden.{i}.weight"], t[f"actor.hidden.{i}.bias"]) for i in range(2)]
    actor.append((t["actor.head.weight"], t["actor.head.bias"]))
    critic = [(t[f"critic.weights.{k}"], t[f"critic.biases.{k}"]) for k in range(3)]
    return actor, critic


def mlp(layers, x: np.ndarray) -> np.ndarray:
    for k, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if k < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def reference(run: Path, obs: np.ndarray, agent_action: np.ndarray | None = None):
    """(tanh of the actor's mean, u_e, u_a) from the saved weights, at agent_action or the policy's own."""
    actor, critic = saved_networks(run)
    mean_action = np.tanh(mlp(actor, obs.astype(np.float64))[:, :1])
    a = mean_action if agent_action is None else agent_action
    x = np.concatenate([obs, a], 1)
    mus, sigmas = [], []
    for i in range(critic[0][0].shape[0]):
        h = mlp([(w[i].T, b[i, 0]) for w, b in critic], x)
        mus.append(h[:, 0])
        sigmas.append(np.log1p(np.exp(h[:, 1])) + 0.1)
    return mean_action, np.var(mus, axis=0), np.mean(np.square(sigmas), axis=0)


def observations(run: Path, n: int = 50) -> np.ndarray:
    return load_agent(run).buffer_observations()[:n]


def test_act_and_uncertainty_follow_the_saved_weights(run):
    agent = load_agent(run)
    obs = observations(run)
    mean_action, u_e, u_a = reference(run, obs)
    np.testing.assert_allclose(agent.act(obs), mean_action, rtol=1e-5, atol=1e-6)  # Box(-1, 1)
    assert agent.act(obs[0]).shape == (1,)
    got_e, got_a = agent.uncertainty(obs, agent.act(obs))
    np.testing.assert_allclose(got_e, u_e, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(got_a, u_a, rtol=1e-5)
    # On another action box, act and uncertainty map between env actions and the agent's [-1, 1].
    agent.action_low, agent.action_high = np.array([-2.0], np.float32), np.array([6.0], np.float32)
    np.testing.assert_allclose(agent.act(obs), -2.0 + 4.0 * (mean_action + 1.0), rtol=1e-5, atol=1e-5)
    env_action = np.full((len(obs), 1), 4.0, np.float32)  # agent action 0.5
    _, ref_e, ref_a = reference(run, obs, np.full((len(obs), 1), 0.5))
    got_e, got_a = agent.uncertainty(obs, env_action)
    np.testing.assert_allclose(got_e, ref_e, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(got_a, ref_a, rtol=1e-5)
    stored = agent.buffer.stored("actions")
    assert np.abs(stored).max() > 0.5
    np.testing.assert_allclose(agent.buffer_env_actions(), -2.0 + 4.0 * (stored + 1.0), rtol=1e-6)


def test_uncertainty_at_is_taken_at_the_deterministic_action_in_bounded_chunks(run, monkeypatch):
    agent = load_agent(run)
    obs = observations(run)
    _, u_e, u_a = reference(run, obs)
    sizes: list[int] = []
    forward = type(agent.agent.critic).forward

    def spy(self, o, a, **kw):
        sizes.append(len(o))
        return forward(self, o, a, **kw)

    monkeypatch.setattr(type(agent.agent.critic), "forward", spy)
    got_e, got_a = agent.uncertainty_at(obs, chunk_size=16)
    assert sizes == [16, 16, 16, 2]
    np.testing.assert_allclose(got_e, u_e, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(got_a, u_a, rtol=1e-5)
    whole_e, _ = agent.uncertainty_at(obs)
    np.testing.assert_allclose(whole_e, got_e, rtol=1e-5, atol=1e-10)
    assert sizes[-1] == len(obs) and got_e.dtype == np.float32 and got_e.shape == got_a.shape == (50,)
    empty = agent.uncertainty_at(obs[:0])
    assert empty[0].shape == (0,)


@pytest.mark.parametrize("channel", ["epistemic", "aleatoric"])
def test_uncertainty_gradient_matches_central_differences(run, channel):
    """d u(s, pi(s)) / ds by autograd (through actor and critics) against central differences of
    `uncertainty_at`, in float64 so that the differences are exact to ~1e-8."""
    agent = load_agent(run)
    agent.agent.actor.double()
    agent.agent.critic.double()
    obs = observations(run, 6).astype(np.float64)
    values, grad = agent.uncertainty_gradient(obs, channel, chunk_size=4)
    which = 0 if channel == "epistemic" else 1
    np.testing.assert_allclose(values, agent.uncertainty_at(obs)[which], rtol=1e-12)
    h = 1e-6
    numeric = np.zeros_like(obs)
    for j in range(obs.shape[1]):
        step = np.zeros(obs.shape[1])
        step[j] = h
        up, down = agent.uncertainty_at(obs + step)[which], agent.uncertainty_at(obs - step)[which]
        numeric[:, j] = (up - down) / (2 * h)
    assert grad.shape == obs.shape and np.abs(grad).max() > 0
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-8 * np.abs(numeric).max())
    np.testing.assert_allclose(agent.uncertainty_gradient(obs, channel)[1], grad, rtol=1e-12)  # unchunked
    # The path through the action matters here: holding pi(s) fixed gives another gradient.
    critic = agent.agent.critic
    fixed = torch.as_tensor(agent.agent.actor.act(torch.as_tensor(obs)).detach())
    held = np.zeros_like(obs)
    for j in range(obs.shape[1]):
        step = torch.zeros(obs.shape[1], dtype=torch.float64)
        step[j] = h
        o = torch.as_tensor(obs)
        with torch.no_grad():
            up, down = (from_members(*critic(o + d, fixed))[which].numpy() for d in (step, -step))
        held[:, j] = (up - down) / (2 * h)
    assert np.abs(held - numeric).max() > 1e-3 * np.abs(numeric).max()
    with pytest.raises(ConfigError, match="channel: must be one of epistemic, aleatoric"):
        agent.uncertainty_gradient(obs, "total")


def test_load_for_inference_needs_no_generator_state(run, tmp_path):
    """A model whose noise generator state is a CUDA one (16 bytes, here faked) loads on the CPU."""
    tensors, meta = load_checkpoint(run / "model.safetensors")
    tensors["noise_rng"] = torch.arange(16, dtype=torch.uint8)
    folder = tmp_path / "from-cuda"
    folder.mkdir()
    save_checkpoint(folder / "model.safetensors", tensors, meta)
    (folder / "buffer.npz").write_bytes((run / "buffer.npz").read_bytes())
    agent = load_agent(folder, device="cpu")
    obs = observations(run)
    np.testing.assert_array_equal(agent.uncertainty_at(obs)[0], load_agent(run).uncertainty_at(obs)[0])
    assert not any(p.requires_grad for p in agent.agent.critic.parameters())
