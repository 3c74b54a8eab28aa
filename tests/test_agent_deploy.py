"""The deployment API of a trained run: acting and uncertainty against formulas computed from the saved
weights, u_e/u_a at the policy's own action (chunked), its gradient against central differences, and loading
for inference whatever device the run trained on."""

from __future__ import annotations

import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import torch

from flightuq.agent import load_agent
from flightuq.agent.checkpoint import load_checkpoint, save_checkpoint
from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.numpy_networks import to_bfloat16
from flightuq.agent.train import Trainer
from flightuq.agent.trained import INFERENCE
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


def peak_bytes(function, *args) -> int:
    """The most memory (numpy's arrays included) held at once while `function(*args)` runs."""
    tracemalloc.start()
    try:
        function(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def observations(run: Path, n: int = 50) -> np.ndarray:
    return load_agent(run).buffer_observations()[:n]


@pytest.mark.parametrize("inference", INFERENCE)
def test_act_and_uncertainty_follow_the_saved_weights(run, inference):
    agent = load_agent(run, inference=inference)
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


def test_numpy_inference_takes_uncertainty_at_the_policy_action_in_chunks(run):
    agent = load_agent(run, inference="numpy")
    obs = observations(run)
    _, u_e, u_a = reference(run, obs)
    got_e, got_a = agent.uncertainty_at(obs, chunk_size=16)  # 16, 16, 16 and a tail of 2 rows
    np.testing.assert_allclose(got_e, u_e, rtol=1e-4, atol=1e-9)  # every row filled, in its own place
    np.testing.assert_allclose(got_a, u_a, rtol=1e-5)
    whole_e, whole_a = agent.uncertainty_at(obs)
    np.testing.assert_allclose(whole_e, u_e, rtol=1e-4, atol=1e-9)
    # Not to the bit: BLAS picks the order in which a dot product sums its K float32 terms by matrix shape
    # and CPU, so a 50-row and a 16-row matmul of the same row may round differently. Each order is within
    # K * eps32 / 2 of the exact sum relative to sum|terms| (Higham's bound); over the critic's three layers
    # (K <= 33 here) and the square of sigma that is a few dozen float32 ulps of u_a at most.
    np.testing.assert_allclose(whole_a, got_a, rtol=64 * np.finfo(np.float32).eps)
    # Chunking bounds the memory a call holds: 16-row chunks of 4096 rows allocate a fraction of one pass.
    many = np.repeat(obs, 82, axis=0)[:4096]
    assert peak_bytes(agent.uncertainty_at, many, 16) * 4 < peak_bytes(agent.uncertainty_at, many, len(many))
    assert got_e.dtype == np.float32 and agent.uncertainty_at(obs[:0])[0].shape == (0,)
    with pytest.raises(ValueError, match="acts deterministically only"):
        agent.act(obs, deterministic=False)
    with pytest.raises(ValueError, match="needs the torch agent"):
        agent.uncertainty_gradient(obs)
    with pytest.raises(ConfigError, match="inference 'jax': must be one of torch, numpy"):
        load_agent(run, inference="jax")


def test_to_bfloat16_rounds_as_torch_does():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 10, 10_000), [0.0, -0.0, 1.0, 1.00390625, 1.01171875, -3.0e-39]])
    x = x.astype(np.float32)  # the last but one are ties between two bfloat16 values (to even)
    expected = torch.from_numpy(x).to(torch.bfloat16).float().numpy()
    np.testing.assert_array_equal(to_bfloat16(x.copy()), expected)


def test_numpy_inference_of_a_bfloat16_run_agrees_with_torch(tmp_path):
    """A run whose critic hidden layers multiply in bfloat16: numpy rounds as torch does, so the two agree
    to float32 summation order (a rounding boundary crossed now and then moves u_e by ~1e-3)."""
    agent = AgentConfig(
        ensemble_size=3,
        hidden_sizes=(32, 32),
        batch_size=32,
        learning_starts=200,
        matmul_precision="bfloat16",
    )
    out = tmp_path / "bf16"
    Trainer(TrainConfig(num_envs=4, total_steps=400, progress=False, agent=agent), out).run()
    on_torch, on_numpy = load_agent(out), load_agent(out, inference="numpy")
    assert on_torch.agent.critic.hidden_matmul_dtype == torch.bfloat16
    obs = observations(out, 200)
    np.testing.assert_allclose(on_numpy.act(obs), on_torch.act(obs), atol=1e-6)
    for got, want in zip(on_numpy.uncertainty_at(obs), on_torch.uncertainty_at(obs), strict=True):
        np.testing.assert_allclose(got, want, rtol=3e-3)
        assert np.median(np.abs(got / want - 1)) < 1e-5
    # float32 products instead of bfloat16 ones differ by far more: the rounding is really emulated
    on_numpy.agent.bfloat16 = False
    loose = on_numpy.uncertainty_at(obs)[0]
    assert np.median(np.abs(loose / on_torch.uncertainty_at(obs)[0] - 1)) > 1e-4


def test_evaluate_and_fly_never_import_torch(run, tmp_path):
    code = (
        "import sys\n"
        "from flightuq.cli import main\n"
        f"assert main(['evaluate', {str(run)!r}, '--episodes', '2', '--no-record']) == 0\n"
        f"assert main(['fly', '--controller', {str(run)!r}, '--episodes', '1', '--out', {str(tmp_path)!r}]) == 0\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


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
