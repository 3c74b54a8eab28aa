"""The deployment API of a trained run and its one inference object (`PolicyInference`, torch and numpy
backends): acting, u_e/u_a and the CVaR risk against formulas computed from the saved weights, chunking
(checked, and not changing any row beyond float32 rounding), the layout check, the gradient against central
differences, and loading for inference whatever device the run trained on."""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from statistics import NormalDist

import numpy as np
import pytest
import torch

from flightuq.agent import load_agent
from flightuq.agent.checkpoint import load_checkpoint, save_checkpoint
from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.inference import PolicyInference
from flightuq.agent.numpy_networks import to_bfloat16
from flightuq.agent.sac import EnsembleSAC
from flightuq.agent.train import Trainer
from flightuq.agent.trained import INFERENCE
from flightuq.agent.uncertainty import from_members
from flightuq.deployment.sources import AgentSource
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


def reference(run: Path, obs: np.ndarray, agent_action: np.ndarray | None = None, alpha: float = 0.5):
    """(tanh of the actor's mean, u_e, u_a, mean_i CVaR_alpha(Z_i)) from the saved weights in float64, at
    agent_action or the policy's own."""
    actor, critic = saved_networks(run)
    mean_action = np.tanh(mlp(actor, obs.astype(np.float64))[:, :1])
    a = mean_action if agent_action is None else agent_action
    x = np.concatenate([obs, a], 1)
    mus, sigmas = [], []
    for i in range(critic[0][0].shape[0]):
        h = mlp([(w[i].T, b[i, 0]) for w, b in critic], x)
        mus.append(h[:, 0])
        sigmas.append(np.log1p(np.exp(h[:, 1])) + 0.1)
    mus, sigmas = np.array(mus), np.array(sigmas)
    z = NormalDist().inv_cdf(alpha)  # CVaR_alpha(N(mu, sigma^2)) = mu - sigma phi(z) / alpha
    risk = np.mean(mus - sigmas * np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi) / alpha, axis=0)
    return mean_action, np.var(mus, axis=0), np.mean(np.square(sigmas), axis=0), risk


def assert_u_close(got: tuple[np.ndarray, np.ndarray], want_e: np.ndarray, want_a: np.ndarray) -> None:
    """float32 networks against the float64 formula: u_e is a variance of nearby means (cancellation)."""
    np.testing.assert_allclose(got[0], want_e, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(got[1], want_a, rtol=1e-5)


def observations(run: Path, n: int = 50) -> np.ndarray:
    return load_agent(run).buffer_observations()[:n]


@pytest.mark.parametrize("inference", INFERENCE)
def test_act_and_uncertainty_follow_the_saved_weights(run, inference):
    agent = load_agent(run, inference=inference)
    obs = observations(run)
    mean_action, u_e, u_a, _ = reference(run, obs)
    np.testing.assert_allclose(agent.act(obs), mean_action, rtol=1e-5, atol=1e-6)  # Box(-1, 1)
    assert agent.act(obs[0]).shape == (1,)
    assert_u_close(agent.uncertainty(obs, agent.act(obs)), u_e, u_a)
    action, *at_policy = agent.policy_and_uncertainty(obs)  # one forward: actor, then critics
    np.testing.assert_allclose(action, mean_action, rtol=1e-5, atol=1e-6)
    assert_u_close(at_policy, u_e, u_a)
    # On another action box, act and uncertainty map between env actions and the agent's [-1, 1].
    agent.action_low, agent.action_high = np.array([-2.0], np.float32), np.array([6.0], np.float32)
    np.testing.assert_allclose(agent.act(obs), -2.0 + 4.0 * (mean_action + 1.0), rtol=1e-5, atol=1e-5)
    env_action = np.full((len(obs), 1), 4.0, np.float32)  # agent action 0.5
    _, ref_e, ref_a, _ = reference(run, obs, np.full((len(obs), 1), 0.5))
    assert_u_close(agent.uncertainty(obs, env_action), ref_e, ref_a)
    np.testing.assert_allclose(agent.policy_and_uncertainty(obs)[0], agent.act(obs), rtol=1e-6)
    stored = agent.buffer.stored("actions")
    assert np.abs(stored).max() > 0.5
    np.testing.assert_allclose(agent.buffer_env_actions(), -2.0 + 4.0 * (stored + 1.0), rtol=1e-6)


@pytest.mark.parametrize("inference", INFERENCE)
def test_uncertainty_at_is_taken_at_the_deterministic_action_in_bounded_chunks(run, inference):
    agent = load_agent(run, inference=inference)
    obs = observations(run)
    _, u_e, u_a, _ = reference(run, obs)
    backend = agent.inference.backend
    sizes: list[int] = []
    heads = backend.heads

    def spy(o, a):
        sizes.append(len(o))
        return heads(o, a)

    backend.heads = spy
    got = agent.uncertainty_at(obs, chunk_size=16)
    assert sizes == [16, 16, 16, 2]
    assert_u_close(got, u_e, u_a)
    whole = agent.uncertainty_at(obs)
    assert sizes[-1] == len(obs)
    # other row counts take other BLAS kernels: equal to float32 rounding, not to the bit
    np.testing.assert_allclose(whole[0], got[0], rtol=1e-5, atol=1e-7 * float(np.abs(u_e).max()))
    np.testing.assert_allclose(whole[1], got[1], rtol=1e-6)
    assert got[0].dtype == np.float32 and got[0].shape == got[1].shape == (50,)
    assert agent.uncertainty_at(obs[:0])[0].shape == (0,)


def test_batches_take_onednn_for_the_square_layers_and_single_rows_addmm(run, monkeypatch):
    from flightuq.agent import torch_networks

    if not torch_networks.onednn_linear_available():
        pytest.skip("this torch build has no oneDNN linear")
    agent = load_agent(run, inference="torch")
    calls: list[int] = []
    linear = torch_networks._linear

    def spy(x, w, b):
        calls.append(len(x))
        return linear(x, w, b)

    monkeypatch.setattr(torch_networks, "_linear", spy)
    for n in (torch_networks.ONEDNN_MIN_ROWS - 1, torch_networks.ONEDNN_MIN_ROWS, 50):
        obs = observations(run, n)
        mean_action, u_e, u_a, _ = reference(run, obs)
        calls.clear()
        action, *got = agent.policy_and_uncertainty(obs)
        # the 32 x 32 layer: the actor's second and each of the 3 critics' second
        assert calls == ([] if n < torch_networks.ONEDNN_MIN_ROWS else [n] * 4)
        np.testing.assert_allclose(action, mean_action, rtol=1e-5, atol=1e-6)
        assert_u_close(got, u_e, u_a)


def test_the_torch_inference_pickles_and_repacks_its_onednn_weights(run):
    import pickle

    source = AgentSource(load_agent(run))
    obs = observations(run, 50)
    copy = pickle.loads(pickle.dumps(source.inference))  # oneDNN's packed tensors cannot be pickled
    assert not copy.backend._work
    got, want = copy.policy_and_uncertainty(obs), source.inference.policy_and_uncertainty(obs)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)  # the same kernels on the same rows


@pytest.mark.parametrize("inference", INFERENCE)
@pytest.mark.parametrize("chunk_size", [-1, 0, 2.5, True, "16"])
def test_chunk_size_must_be_a_positive_integer_on_every_backend(run, inference, chunk_size):
    agent = load_agent(run, inference=inference)
    obs = observations(run, 4)
    message = f"chunk_size {chunk_size!r}: must be an integer >= 1"
    calls = [
        lambda: agent.uncertainty_at(obs, chunk_size=chunk_size),
        lambda: agent.policy_and_uncertainty(obs, chunk_size=chunk_size),
        lambda: agent.inference.act(obs, chunk_size=chunk_size),
        lambda: agent.inference.uncertainty(obs, obs[:, :1], chunk_size=chunk_size),
    ]
    if inference == "torch":
        calls.append(lambda: agent.uncertainty_gradient(obs, chunk_size=chunk_size))
    for call in calls:
        with pytest.raises(ConfigError) as raised:
            call()
        assert message in str(raised.value) and "\n" not in str(raised.value)
    with pytest.raises(ConfigError, match="chunk_size"):
        PolicyInference(agent.inference.backend, *_weights_of(run), chunk_size=chunk_size)


def _weights_of(run: Path):
    from flightuq.agent.inference import network_weights

    tensors, meta = load_checkpoint(run / "model.safetensors", arrays="numpy")
    return network_weights(tensors, meta["obs_dim"], meta["act_dim"]), 0.1, None


def test_the_monitor_source_scores_candidates_and_the_policy_from_the_saved_weights(run):
    """`AgentSource`: the risk (mean over members of CVaR_alpha) and (u_e, u_a) at given env actions, and the
    policy's action with (u_e, u_a) at it, against the float64 formulas."""
    agent = load_agent(run)
    source = AgentSource(agent)
    obs = observations(run, 20)
    alpha = agent.config.agent.cvar_alpha
    mean_action, u_e, u_a, _ = reference(run, obs, alpha=alpha)
    assert_u_close(source(obs), u_e, u_a)
    action, *at_policy = source.policy_and_uncertainty(obs)
    np.testing.assert_allclose(action, mean_action, rtol=1e-5, atol=1e-6)  # the env's Box is [-1, 1] here
    assert_u_close(at_policy, u_e, u_a)
    actions = np.linspace(-1.0, 1.0, len(obs), dtype=np.float32)[:, None]
    _, ref_e, ref_a, ref_risk = reference(run, obs, actions.astype(np.float64), alpha)
    risk, *u = source.candidates(obs, actions)
    np.testing.assert_allclose(risk, ref_risk, rtol=1e-5, atol=1e-5)
    assert_u_close(u, ref_e, ref_a)
    assert source.inference.ensemble_size == 3 and not source.inference.backend.bfloat16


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
    np.testing.assert_allclose(values, agent.uncertainty_at(obs)[which], rtol=1e-9)  # float64 inference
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


def test_numpy_inference_refuses_what_needs_torch(run):
    agent = load_agent(run, inference="numpy")
    obs = observations(run)
    with pytest.raises(ValueError, match="acts deterministically only"):
        agent.act(obs, deterministic=False)
    with pytest.raises(ValueError, match="needs the torch agent"):
        agent.uncertainty_gradient(obs)
    with pytest.raises(ConfigError, match="inference 'jax': must be one of torch, numpy"):
        load_agent(run, inference="jax")


def _bad_layouts():
    def drop(t):
        del t["critic.biases.1"]

    def extra(t):
        t["critic.norm.weight"] = np.ones(32, np.float32)

    def wide(t):
        t["critic.weights.2"] = np.concatenate([t["critic.weights.2"]] * 2, axis=2)[:, :, :3]
        t["critic.biases.2"] = np.concatenate([t["critic.biases.2"]] * 2, axis=2)[:, :, :3]

    def unchained(t):
        t["actor.hidden.1.weight"] = t["actor.hidden.1.weight"][:, :31]

    return [
        (drop, "no tensor critic.biases.1"),
        (extra, "unknown tensor critic.norm.weight"),
        (wide, "last layer has 3 outputs, expected 2"),
        (unchained, "actor.hidden.1.weight has shape (32, 31), expected (32, 32)"),
    ]


@pytest.mark.parametrize(("mutate", "message"), _bad_layouts(), ids=["missing", "extra", "wide", "shape"])
def test_the_layout_check_refuses_networks_it_does_not_know(run, tmp_path, mutate, message):
    """A network other than the known layout is refused in one line naming the tensor, by both backends'
    constructor and by loading: never a silent other path, never a traceback from inside a matmul."""
    tensors, meta = load_checkpoint(run / "model.safetensors", arrays="numpy")
    tensors = dict(tensors)
    mutate(tensors)
    with pytest.raises(ConfigError, match=re.escape(message)):
        PolicyInference.from_tensors(tensors, meta["obs_dim"], meta["act_dim"], AgentConfig())
    folder = tmp_path / "odd"
    folder.mkdir()
    save_checkpoint(
        folder / "model.safetensors", {k: torch.from_numpy(v.copy()) for k, v in tensors.items()}, meta
    )
    (folder / "buffer.npz").write_bytes((run / "buffer.npz").read_bytes())
    with pytest.raises(ConfigError) as raised:
        load_agent(folder, inference="numpy")
    assert str(raised.value).startswith(f"{folder / 'model.safetensors'}: network layout: ")


def test_the_layout_check_refuses_networks_without_hidden_layers():
    linear = EnsembleSAC(8, 1, AgentConfig(ensemble_size=3, hidden_sizes=()), for_training=False)
    with pytest.raises(ConfigError, match=">= 1 hidden layer each"):
        PolicyInference.of_sac(linear)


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
    tensors, meta = load_checkpoint(out / "model.safetensors", arrays="numpy")
    float32 = replace(on_torch.config.agent, matmul_precision="float32")
    loose = PolicyInference.from_tensors(tensors, meta["obs_dim"], meta["act_dim"], float32).uncertainty_at(
        obs
    )[0]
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
