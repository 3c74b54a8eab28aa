"""The agent's formulas against independent computations: uncertainty, CVaR, losses, schedules, networks."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from flightuq.agent import losses
from flightuq.agent.config import AgentConfig
from flightuq.agent.networks import GaussianCriticEnsemble
from flightuq.agent.sac import Batch, EnsembleSAC
from flightuq.agent.schedules import scheduled_value
from flightuq.agent.uncertainty import ensemble_uncertainty, from_members

OBS, ACT, N, H = 5, 1, 3, 64
torch.set_num_threads(1)  # the project's default; 2 threads on these small nets are many times slower


def make_critic(seed: int = 0, n: int = N) -> GaussianCriticEnsemble:
    return GaussianCriticEnsemble(
        OBS, ACT, n, (H, H), sigma_min=0.1, sigma_max=None, generator=torch.Generator().manual_seed(seed)
    )


def member_numpy(critic: GaussianCriticEnsemble, i: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Member i as a plain numpy MLP (independent of the batched torch code)."""
    ws = [w.detach().numpy()[i].astype(np.float64) for w in critic.weights]
    bs = [b.detach().numpy()[i, 0].astype(np.float64) for b in critic.biases]
    h = x.astype(np.float64)
    for k, (w, b) in enumerate(zip(ws, bs, strict=True)):
        h = h @ w + b
        if k < len(ws) - 1:
            h = np.maximum(h, 0.0)
    sigma = np.log1p(np.exp(h[:, 1])) + critic.sigma_min
    return h[:, 0], sigma


def test_uncertainty_is_variance_of_means_and_mean_of_variances():
    critic = make_critic()
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(40, OBS)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(40, ACT)).astype(np.float32)
    u_e, u_a = ensemble_uncertainty(critic, obs, act)
    members = [member_numpy(critic, i, np.concatenate([obs, act], 1)) for i in range(N)]
    mus = np.stack([m for m, _ in members])
    sigmas = np.stack([s for _, s in members])
    np.testing.assert_allclose(u_e, mus.var(axis=0), rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(u_a, (sigmas**2).mean(axis=0), rtol=1e-5)
    assert u_e.shape == u_a.shape == (40,)


@pytest.mark.parametrize("array", [torch.tensor, np.array], ids=["torch", "numpy"])
def test_from_members_population_variance(array):
    """The one formula, on the training modules' tensors and on the inference object's numpy arrays."""
    mu = array([[1.0, 0.0], [3.0, 0.0], [5.0, 0.0]])
    sigma = array([[1.0, 2.0], [2.0, 2.0], [3.0, 2.0]])
    u_e, u_a = from_members(mu, sigma)
    assert u_e.tolist() == pytest.approx([8.0 / 3.0, 0.0])
    assert u_a.tolist() == pytest.approx([14.0 / 3.0, 4.0])


@pytest.mark.parametrize("alpha", [0.05, 0.25, 0.9])
def test_cvar_closed_form_matches_monte_carlo(alpha):
    mu, sigma = 2.0, 3.0
    z = np.sort(np.random.default_rng(0).normal(mu, sigma, size=2_000_000))
    mc = z[: int(alpha * z.size)].mean()  # mean of the worst alpha-fraction
    closed = losses.gaussian_cvar(torch.tensor(mu), torch.tensor(sigma), alpha).item()
    assert closed == pytest.approx(mc, abs=0.01 * sigma)


def test_cvar_alpha_one_is_the_mean_and_bad_alpha_is_refused():
    assert losses.gaussian_cvar(torch.tensor(1.5), torch.tensor(4.0), 1.0).item() == 1.5
    for bad in (0.0, -0.1, 1.01):
        with pytest.raises(ValueError, match=r"\(0, 1\]"):
            losses.cvar_coefficient(bad)


def test_schedules_follow_their_formulas():
    assert scheduled_value("constant", 1e-3, 10**6, 100) == 1e-3
    assert scheduled_value("linear", 1e-2, 250, 1000) == pytest.approx(7.5e-3)
    assert scheduled_value("linear", 1e-2, 5000, 1000) == 0.0
    assert scheduled_value("exp", 1e-3, 2000, 1000) == pytest.approx(1e-3 * math.exp(-2.0))
    assert scheduled_value("step", 1e-2, 2500, 1000, factor=0.5) == pytest.approx(2.5e-3)
    with pytest.raises(ValueError, match="allowed"):
        scheduled_value("cosine", 1.0, 0, 1)


def test_next_state_rules():
    mu = torch.tensor([[1.0, 5.0], [2.0, 3.0]])
    sigma = torch.tensor([[0.5, 0.6], [0.7, 0.8]])
    m, s = losses.next_state_return(mu, sigma, "pair_min")
    assert m.tolist() == [1.0, 3.0] and s.tolist() == pytest.approx([0.5, 0.8])
    m, s = losses.next_state_return(mu, sigma, "mean_minus_std", k=2.0)
    assert m.tolist() == pytest.approx([1.5 - 2 * 0.5, 4.0 - 2 * 1.0])
    assert s.tolist() == pytest.approx([math.sqrt((0.25 + 0.49) / 2), math.sqrt((0.36 + 0.64) / 2)])


@pytest.mark.parametrize("kind", ["dsac", "nll"])
def test_critic_loss_falls_and_sigma_learns_the_target_spread(kind):
    """On a fixed batch with noisy targets y ~ N(m(x), 0.5^2), the loss falls and sigma approaches 0.5."""
    torch.manual_seed(0)
    critic = make_critic(seed=3)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(128, OBS, generator=gen)
    act = torch.rand(128, ACT, generator=gen) * 2 - 1
    mean_target = obs[:, 0] + 0.5 * act[:, 0]
    opt = torch.optim.Adam(critic.parameters(), lr=3e-3)
    mean_sigma = torch.ones(N)
    first = last = None
    for _ in range(400):
        y_sample = mean_target + 0.5 * torch.randn(128, generator=gen)
        mu, sigma = critic(obs, act)
        mean_sigma.lerp_(sigma.detach().mean(1), 0.05)
        if kind == "dsac":
            loss = losses.dsac_critic_loss(mu, sigma, mean_target, y_sample, mean_sigma)
        else:
            loss = losses.gaussian_nll_critic_loss(mu, sigma, y_sample, mean_sigma)
        opt.zero_grad()
        loss.backward()
        opt.step()
        # The DSAC loss' value is not an objective on its own; compare the fit error it drives.
        err = ((mu - mean_target).square().mean() + (sigma - 0.5).square().mean()).item()
        first = err if first is None else first
        last = err
    assert last < 0.1 * first
    mu, sigma = critic(obs, act)
    assert sigma.mean().item() == pytest.approx(0.5, abs=0.08)


def test_weight_gradient_from_first_rows_only():
    """The fused forward gives critic weights the gradient of the first rows alone, and the actions of the
    other rows their ordinary gradient (the first rows' actions none)."""
    critic = make_critic()
    gen = torch.Generator().manual_seed(2)
    obs = torch.randn(16, OBS, generator=gen)
    act = (torch.rand(16, ACT, generator=gen) * 2 - 1).requires_grad_(True)

    mu, sigma = critic(obs, act, weight_grad_rows=8)
    (mu.square().sum() + sigma.sum()).backward()
    fused_w = [w.grad.clone() for w in critic.weights]
    fused_a = act.grad.clone()

    critic.zero_grad()
    act.grad = None
    mu, sigma = critic(obs[:8], act[:8])
    (mu.square().sum() + sigma.sum()).backward()
    for g_fused, w in zip(fused_w, critic.weights, strict=True):
        torch.testing.assert_close(g_fused, w.grad)
    a2 = act.detach().clone().requires_grad_(True)
    mu, sigma = critic(obs, a2)
    (mu.square().sum() + sigma.sum()).backward()
    torch.testing.assert_close(fused_a[8:], a2.grad[8:])
    assert bool((fused_a[:8] == 0).all()) and bool((a2.grad[:8] != 0).any())


@pytest.mark.parametrize("hidden", [(H, H), (H, H, H)])
def test_hand_written_backward_matches_plain_autograd(hidden):
    """Every parameter's and the actions' gradient equal those of the same ensemble written with plain
    torch ops (autograd's own baddbmm and relu backward), one and two hidden-to-hidden layers."""
    critic = GaussianCriticEnsemble(
        OBS, ACT, N, hidden, sigma_min=0.1, sigma_max=None, generator=torch.Generator().manual_seed(6)
    )
    gen = torch.Generator().manual_seed(7)
    obs = torch.randn(24, OBS, generator=gen)
    act = (torch.rand(24, ACT, generator=gen) * 2 - 1).requires_grad_(True)
    mu, sigma = critic(obs, act)
    (mu.square().sum() + sigma.sum()).backward()

    ref_w = [w.detach().clone().requires_grad_(True) for w in critic.weights]
    ref_b = [b.detach().clone().requires_grad_(True) for b in critic.biases]
    ref_a = act.detach().clone().requires_grad_(True)
    h = torch.cat([obs, ref_a], dim=-1).expand(N, -1, -1)
    for k, (w, b) in enumerate(zip(ref_w, ref_b, strict=True)):
        h = torch.baddbmm(b, h, w)
        if k < len(ref_w) - 1:
            h = torch.relu(h)
    ref_sigma = torch.nn.functional.softplus(h[..., 1]) + 0.1
    (h[..., 0].square().sum() + ref_sigma.sum()).backward()

    torch.testing.assert_close(mu, h[..., 0])
    for ours, ref in zip([*critic.weights, *critic.biases], [*ref_w, *ref_b], strict=True):
        torch.testing.assert_close(ours.grad, ref.grad)
    torch.testing.assert_close(act.grad, ref_a.grad)


def test_epistemic_uncertainty_grows_away_from_the_training_data():
    """Fit the ensemble on a narrow box of states; u_e far outside it exceeds u_e on it."""
    critic = make_critic(seed=5)
    gen = torch.Generator().manual_seed(0)
    opt = torch.optim.Adam(critic.parameters(), lr=1e-3)
    for _ in range(300):
        obs = 0.1 * torch.rand(64, OBS, generator=gen)
        act = 0.1 * torch.rand(64, ACT, generator=gen)
        target = 3.0 + obs.sum(1)
        mu, sigma = critic(obs, act)
        loss = losses.dsac_critic_loss(mu, sigma, target, target, torch.ones(N))
        opt.zero_grad()
        loss.backward()
        opt.step()
    near_obs = 0.1 * torch.rand(500, OBS, generator=gen)
    near_act = 0.1 * torch.rand(500, ACT, generator=gen)
    far_obs = 3.0 + torch.rand(500, OBS, generator=gen)
    far_act = torch.rand(500, ACT, generator=gen) * 2 - 1
    u_near, _ = ensemble_uncertainty(critic, near_obs, near_act)
    u_far, _ = ensemble_uncertainty(critic, far_obs, far_act)
    assert u_far.mean() > 10.0 * u_near.mean()


def _batch(rng: np.random.Generator, b: int = 32) -> Batch:
    return Batch.from_numpy(
        (
            rng.normal(size=(b, OBS)).astype(np.float32),
            rng.uniform(-1, 1, (b, ACT)).astype(np.float32),
            rng.normal(size=b).astype(np.float32),
            rng.normal(size=(b, OBS)).astype(np.float32),
            (rng.random(b) < 0.2).astype(np.float32),
        ),
        torch.device("cpu"),
    )


def tiny_config(**kw) -> AgentConfig:
    """float32 unless asked: the hand computations below are float64 numpy."""
    kw.setdefault("matmul_precision", "float32")
    return AgentConfig(ensemble_size=N, hidden_sizes=(H, H), batch_size=32, **kw).validate()


def test_reward_shaping_enters_the_targets_with_the_given_lambdas():
    """With gamma = 0 the mean target is the shaped reward r + lambda_e u_e - lambda_a u_a itself."""
    agent = EnsembleSAC(OBS, ACT, tiny_config(gamma=0.0))
    batch = _batch(np.random.default_rng(0))
    seen = {}
    orig = losses.dsac_critic_loss

    def spy(mu, sigma, y_mean, y_sample, *a, **k):
        seen["y_mean"], seen["mu"], seen["sigma"] = y_mean, mu.detach(), sigma.detach()
        return orig(mu, sigma, y_mean, y_sample, *a, **k)

    losses.dsac_critic_loss = spy
    try:
        agent.update(batch, lambda_e=0.3, lambda_a=0.7)
    finally:
        losses.dsac_critic_loss = orig
    u_e = seen["mu"].var(0, correction=0)
    u_a = seen["sigma"].square().mean(0)
    torch.testing.assert_close(seen["y_mean"], batch.rew + 0.3 * u_e - 0.7 * u_a)


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_update_is_deterministic_for_a_seed(precision):
    stats = []
    for _ in range(2):
        agent = EnsembleSAC(OBS, ACT, tiny_config(seed=7, matmul_precision=precision))
        rng = np.random.default_rng(0)
        stats.append([agent.update(_batch(rng), 1e-3, 0.0) for _ in range(5)])
    assert stats[0] == stats[1]


def test_bfloat16_hidden_matmuls_match_float32_to_bfloat16_precision():
    """Mixed precision changes the hidden layer's matmul inputs only: outputs and every gradient stay
    float32 and agree with the float32 pass to about bfloat16's 3 significant digits."""
    gen = torch.Generator().manual_seed(3)
    obs = torch.randn(32, OBS, generator=gen)
    act = torch.rand(32, ACT, generator=gen) * 2 - 1
    results = []
    for dtype in (None, torch.bfloat16):
        critic = make_critic(seed=4)
        critic.hidden_matmul_dtype = dtype
        a = act.clone().requires_grad_(True)
        mu, sigma = critic(obs, a, weight_grad_rows=16)
        (mu.square().sum() + sigma.sum()).backward()
        with torch.no_grad():
            mu_ng, _ = critic(obs, act)
        results.append((mu, [w.grad for w in critic.weights], a.grad, mu_ng))
    (mu32, gw32, ga32, ng32), (mu16, gw16, ga16, ng16) = results
    assert mu16.dtype == torch.float32 and all(g.dtype == torch.float32 for g in gw16)
    assert not torch.equal(mu16, mu32)  # the bfloat16 path did run
    torch.testing.assert_close(mu16, mu32, rtol=2e-2, atol=2e-2)
    torch.testing.assert_close(ng16, ng32, rtol=2e-2, atol=2e-2)
    torch.testing.assert_close(ga16, ga32, rtol=5e-2, atol=5e-2)
    for g16, g32 in zip(gw16, gw32, strict=True):
        assert (g16 - g32).norm() < 3e-2 * g32.norm()


def reference_critic(critic: GaussianCriticEnsemble, obs: torch.Tensor, act: torch.Tensor):
    """(mu, sigma), (N, B), of the ensemble written with plain torch ops on copies of its parameters (so
    autograd's own backward runs), differentiable in obs and act."""
    h = torch.cat([obs, act], dim=-1).expand(critic.ensemble_size, -1, -1)
    weights = [w.detach() for w in critic.weights]
    for k, (w, b) in enumerate(zip(weights, [b.detach() for b in critic.biases], strict=True)):
        h = torch.baddbmm(b, h, w)
        if k < len(weights) - 1:
            h = torch.relu(h)
    return h[..., 0], torch.nn.functional.softplus(h[..., 1]) + critic.sigma_min


def squashed_sample(actor, obs: torch.Tensor, noise: torch.Tensor):
    """a = tanh(u), u = m + std * noise, and log pi(a|s) by torch.distributions (change of variables)."""
    mean, log_std = actor.distribution(obs)
    u = mean + log_std.exp() * noise
    base = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
    return torch.tanh(u), (base - torch.log1p(-torch.tanh(u.double()).square()).float()).sum(-1)


def shaped_update(agent: EnsembleSAC, batch: Batch, lambda_e: float, lambda_a: float) -> dict:
    """Run one update and return what it fed the DSAC loss, plus the networks and noise before it."""
    before = {
        "actor": copy.deepcopy(agent.actor),
        "critic": copy.deepcopy(agent.critic),
        "target": copy.deepcopy(agent.target_critic),
        "alpha": float(agent.log_entropy_coef.detach().exp()),
        "noise": agent.noise.get_state(),
    }
    seen = {}
    orig = losses.dsac_critic_loss

    def spy(mu, sigma, y_mean, y_sample, *a, **k):
        seen.update(y_mean=y_mean, y_sample=y_sample)
        return orig(mu, sigma, y_mean, y_sample, *a, **k)

    losses.dsac_critic_loss = spy
    try:
        agent.update(batch, lambda_e=lambda_e, lambda_a=lambda_a)
    finally:
        losses.dsac_critic_loss = orig
    return {**before, **seen}


@pytest.mark.parametrize(
    ("rule", "noise_clip"), [("pair_min", None), ("mean_minus_std", None), ("mean", None), ("pair_min", 0.3)]
)
def test_targets_with_discount_match_a_hand_computation(rule, noise_clip):
    """y = r~ + gamma (1 - terminated) (mu' - alpha log pi(a'|s')) with r~ = r + lambda_e u_e - lambda_a u_a,
    each target rule's (mu', sigma') of the target members (numpy), and z' = mu' + sigma' clip(xi)."""
    cfg = tiny_config(
        gamma=0.9, initial_entropy_coef=0.3, target_rule=rule, target_std_k=1.5, target_noise_clip=noise_clip
    )
    agent = EnsembleSAC(OBS, ACT, cfg)
    with torch.no_grad():  # targets unlike the online critics, so that using the wrong ones shows
        for p in agent.target_critic.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    batch = _batch(np.random.default_rng(3))
    b = batch.obs.shape[0]
    got = shaped_update(agent, batch, lambda_e=0.2, lambda_a=0.1)

    # The update's draws, in its documented order: action noise (2B), the pair (pair_min), the target xi.
    gen = torch.Generator().set_state(got["noise"])
    noise = torch.randn(2 * b, ACT, generator=gen)
    pair = torch.randperm(N, generator=gen)[:2].numpy() if rule == "pair_min" else None
    xi = torch.randn(b, generator=gen).numpy().astype(np.float64)
    with torch.no_grad():
        next_act, next_logp = squashed_sample(got["actor"], batch.next_obs, noise[b:])
    x = np.concatenate([batch.obs.numpy(), batch.act.numpy()], 1)
    online = [member_numpy(got["critic"], i, x) for i in range(N)]
    mus, sigmas = np.stack([m for m, _ in online]), np.stack([s for _, s in online])
    shaped = batch.rew.numpy() + 0.2 * mus.var(0) - 0.1 * (sigmas**2).mean(0)
    xn = np.concatenate([batch.next_obs.numpy(), next_act.numpy()], 1)
    target = [member_numpy(got["target"], i, xn) for i in range(N)]
    t_mu, t_sigma = np.stack([m for m, _ in target]), np.stack([s for _, s in target])
    if rule == "pair_min":
        lower = np.where(t_mu[pair[0]] <= t_mu[pair[1]], pair[0], pair[1])
        mu_next, sigma_next = t_mu[lower, np.arange(b)], t_sigma[lower, np.arange(b)]
    else:
        mu_next = t_mu.mean(0) - (1.5 * t_mu.std(0) if rule == "mean_minus_std" else 0.0)
        sigma_next = np.sqrt((t_sigma**2).mean(0))
    if noise_clip is not None:
        assert np.abs(xi).max() > noise_clip  # the clamp matters on this batch
        xi = np.clip(xi, -noise_clip, noise_clip)
    alive = 1.0 - batch.terminated.numpy()
    soft = got["alpha"] * next_logp.numpy()
    y_mean = shaped + 0.9 * alive * (mu_next - soft)
    y_sample = shaped + 0.9 * alive * (mu_next + sigma_next * xi - soft)
    np.testing.assert_allclose(got["y_mean"].numpy(), y_mean, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(got["y_sample"].numpy(), y_sample, rtol=1e-4, atol=1e-4)
    # Terminated rows are the shaped reward alone; the others bootstrap (the batch has both).
    ended = batch.terminated.numpy() == 1
    assert 0 < ended.sum() < b
    np.testing.assert_allclose(got["y_mean"].numpy()[ended], shaped[ended], rtol=1e-5, atol=1e-5)
    assert np.all(np.abs(y_mean - shaped)[~ended] > 1e-3)


def test_polyak_averaging_at_rate_tau():
    agent = EnsembleSAC(OBS, ACT, tiny_config(tau=0.1))
    before = [p.detach().clone() for p in agent.target_critic.parameters()]
    agent.update(_batch(np.random.default_rng(0)), 0.0, 0.0)
    for old, online, new in zip(
        before, agent.critic.parameters(), agent.target_critic.parameters(), strict=True
    ):
        assert not torch.equal(online, old)  # the critics moved, so the rate shows
        torch.testing.assert_close(new, 0.9 * old + 0.1 * online.detach(), rtol=1e-6, atol=1e-7)


def cvar_objective(actor, critic, obs: torch.Tensor, noise: torch.Tensor, alpha: float) -> torch.Tensor:
    """SAC's actor objective with the risk measure: mean_B [ mean_i CVaR_alpha(Z_i(s, a~)) - alpha log pi ],
    CVaR of N(mu, sigma^2) = mu - sigma phi(Phi^-1(a)) / a at a = 0.5 (phi(0) / 0.5 = 0.7979)."""
    act, logp = squashed_sample(actor, obs, noise)
    mu, sigma = reference_critic(critic, obs, act)
    return ((mu - 2.0 * sigma / math.sqrt(2.0 * math.pi)).mean(0) - alpha * logp).mean()


def test_actor_step_ascends_the_cvar_objective():
    """Adam's first step moves each actor parameter by -lr * sign of the actor loss' gradient: every one
    moves along the gradient of the CVaR objective (computed independently, with the critics before the step),
    and the objective rises."""
    agent = EnsembleSAC(OBS, ACT, tiny_config(actor_lr=1e-4, initial_entropy_coef=0.2, cvar_alpha=0.5))
    batch = _batch(np.random.default_rng(4))
    b = batch.obs.shape[0]
    got = shaped_update(agent, batch, 0.0, 0.0)
    noise = torch.randn(2 * b, ACT, generator=torch.Generator().set_state(got["noise"]))[:b]
    objective = cvar_objective(got["actor"], got["critic"], batch.obs, noise, got["alpha"])
    grads = torch.autograd.grad(objective, list(got["actor"].parameters()))
    for g, old, new in zip(grads, got["actor"].parameters(), agent.actor.parameters(), strict=True):
        clear = g.abs() > 1e-3 * g.abs().max()
        assert clear.sum() > 0
        assert torch.equal(torch.sign(new - old)[clear], torch.sign(g)[clear])
    with torch.no_grad():
        after = cvar_objective(agent.actor, got["critic"], batch.obs, noise, got["alpha"])
    assert after > objective + 1e-6


@pytest.mark.parametrize(("target_entropy", "alpha_rises"), [(5.0, True), (-50.0, False)])
def test_entropy_tuning_moves_alpha_towards_the_target(target_entropy, alpha_rises):
    """J(log alpha) = -log alpha (log pi + H_target): entropy below the target (H_target = 5 nats is more
    than any action in [-1, 1] has) raises alpha, entropy above it (-50) lowers it."""
    agent = EnsembleSAC(OBS, ACT, tiny_config(target_entropy=target_entropy))
    before = float(agent.log_entropy_coef.detach())
    agent.update(_batch(np.random.default_rng(5)), 0.0, 0.0)
    after = float(agent.log_entropy_coef.detach())
    assert (after > before) == alpha_rises and after != before


def test_mean_fit_mse_and_huber_follow_their_formulas():
    mu = torch.tensor([0.0, 10.0, 80.0, -130.0])
    y = torch.zeros(4)
    assert losses.mean_fit(mu, y, "mse", 50.0).tolist() == [0.0, 50.0, 3200.0, 8450.0]
    assert losses.mean_fit(mu, y, "huber", 50.0).tolist() == [0.0, 50.0, 50 * (80 - 25), 50 * (130 - 25)]
    with pytest.raises(ValueError, match="allowed: mse, huber"):
        losses.mean_fit(mu, y, "l1", 50.0)


def test_huber_mean_loss_caps_the_mean_gradient_at_delta():
    mu = torch.tensor([[0.0, 0.0]], requires_grad=True)
    sigma = torch.ones(1, 2)
    y = torch.tensor([10.0, 200.0])
    for kind, expected in (("mse", [-10.0, -200.0]), ("huber", [-10.0, -50.0])):
        mu.grad = None
        losses.dsac_critic_loss(mu, sigma, y, y, torch.ones(1), mean_loss=kind, huber_delta=50.0).backward()
        # weight clip(1 / (1 + 0.1), 0.1, 10) on each row's term, averaged over the 2 rows
        np.testing.assert_allclose(mu.grad[0].numpy(), np.array(expected) / 1.1 / 2, rtol=1e-6)
