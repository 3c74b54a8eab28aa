"""Distributional critic losses (DSAC-T style and plain Gaussian NLL), the target rule, and Gaussian CVaR.

Notation (per member i, per sample): the critic predicts Z_i(s, a) = N(mu_i, sigma_i^2). From the target
networks the next-state return is Z'(s', a') = N(mu', sigma'^2) with a' ~ pi(.|s'), and

    y_mean   = r + gamma (1 - terminated) (mu' - alpha log pi(a'|s'))            expected-value target
    y_sample = r + gamma (1 - terminated) (z' - alpha log pi(a'|s')),  z' ~ N(mu', sigma'^2)
"""

from __future__ import annotations

import math
from statistics import NormalDist

import torch

from flightuq.agent.config import CRITIC_LOSSES, MEAN_LOSSES, TARGET_RULES  # noqa: F401 (re-exported)


def cvar_coefficient(alpha: float) -> float:
    """c(alpha) = phi(Phi^-1(alpha)) / alpha, so that CVaR_alpha(N(mu, sigma^2)) = mu - c(alpha) sigma.

    CVaR_alpha is the mean of the worst alpha-fraction of returns; alpha = 1 gives c = 0 (the mean).
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"CVaR level must be in (0, 1], got {alpha}")
    if alpha == 1.0:
        return 0.0
    z = NormalDist().inv_cdf(alpha)
    return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi) / alpha


def gaussian_cvar(mu: torch.Tensor, sigma: torch.Tensor, alpha: float) -> torch.Tensor:
    """Closed-form lower-tail CVaR_alpha of N(mu, sigma^2): mu - sigma phi(Phi^-1(alpha)) / alpha."""
    return mu - cvar_coefficient(alpha) * sigma


def next_state_return(
    mu: torch.Tensor, sigma: torch.Tensor, rule: str, k: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Collapse target members (M, B) into one next-state distribution (mu', sigma') of shape (B,).

    Rules:
      "pair_min"        the caller passes a random pair of members (M = 2); per sample, the member with
                        the lower mean is taken, with its own sigma (clipped double-Q, as DSAC-T with
                        two critics; REDQ-style random pairs for N > 2).
      "mean_minus_std"  mu' = mean_i mu_i - k std_i(mu_i): pessimism grows with the ensemble's disagreement;
                        sigma' = sqrt(mean_i sigma_i^2).
      "mean"            mu' = mean_i mu_i, sigma' = sqrt(mean_i sigma_i^2) (no pessimism).
    """
    if rule == "pair_min":
        lower = mu.argmin(dim=0, keepdim=True)
        return mu.gather(0, lower)[0], sigma.gather(0, lower)[0]
    sigma_next = sigma.square().mean(dim=0).sqrt()
    if rule == "mean_minus_std":
        return mu.mean(dim=0) - k * mu.std(dim=0, correction=0), sigma_next
    if rule == "mean":
        return mu.mean(dim=0), sigma_next
    raise ValueError(f"unknown target rule {rule!r}; allowed: {', '.join(TARGET_RULES)}")


def dsac_critic_loss(
    mu: torch.Tensor,
    sigma: torch.Tensor,
    y_mean: torch.Tensor,
    y_sample: torch.Tensor,
    mean_sigma: torch.Tensor,
    clip_sigmas: float = 3.0,
    eps: float = 0.1,
    mean_loss: str = "mse",
    huber_delta: float = 50.0,
) -> torch.Tensor:
    """DSAC-T critic loss (Duan et al., "DSAC-T", public code Jingliang-Duan/DSAC-v2), per member, summed
    over members and averaged over the batch.

    mu, sigma: (N, B) predictions; y_mean, y_sample: (B,) targets; mean_sigma: (N,) running mean of each
    member's sigma (the "b" of DSAC-T). For member i:

        y_clip = mu_d + clip(y_sample - mu_d, -c b_i, c b_i)        (mu_d, sigma_d: detached copies)
        w_i    = clip(b_i^2 / (sigma_d^2 + eps), 0.1, 10)            variance-based gradient scaling
        L_i    = w_i [ m(mu - y_mean) + sigma (sigma_d^2 - (mu_d - y_clip)^2) / (sigma_d + eps) ]

    with the mean term m(x) = x^2 / 2 ("mse") or DSAC-v2's Huber ("huber": x^2 / 2 for |x| <= delta,
    delta (|x| - delta / 2) beyond, so a TD error's gradient is at most delta).

    The mean is fit to the expected-value target (low-variance "expected value substitution"); the sigma
    gradient w (sigma_d^2 - (y_clip - mu_d)^2) / (sigma_d + eps) vanishes where sigma^2 equals the squared
    sampled TD error, i.e. sigma learns the spread of the return.

    Where DSAC-v2's code differs: it puts a 1/2 on the squared error inside the sigma term, which halves
    that fixed point (we use the NLL's); its mean term is Huber with delta = 50 (`mean_loss="huber"`; mse
    by default, see `mean_fit`); it clamps the sampled target's standard-normal draw to +-3
    (`AgentConfig.target_noise_clip`, off by default: the +-c b_i clip above already bounds the sampled
    target, and the clamp would shrink the spread sigma learns by 1.3 %).
    """
    mu_d = mu.detach()
    sigma_d = sigma.detach()
    bound = clip_sigmas * mean_sigma.unsqueeze(1)
    y_clip = mu_d + torch.maximum(torch.minimum(y_sample - mu_d, bound), -bound)
    weight = (mean_sigma.unsqueeze(1).square() / (sigma_d.square() + eps)).clamp(0.1, 10.0)
    mean_term = mean_fit(mu, y_mean, mean_loss, huber_delta)
    sigma_term = sigma * (sigma_d.square() - (mu_d - y_clip).square()) / (sigma_d + eps)
    return (weight * (mean_term + sigma_term)).sum(dim=0).mean()


def mean_fit(mu: torch.Tensor, y: torch.Tensor, kind: str, delta: float) -> torch.Tensor:
    """Per-element mean term: (mu - y)^2 / 2, or its Huber form with threshold delta.

    "mse" is the default: in a 20 k-step run of the default config on the paper scenario, 990 of 1.15 M
    sampled rows (0.09 %) had a member's |TD error| above DSAC-v2's delta = 50 (at most 161), half of them
    the terminal steps (success bonus 100, detection), where the full gradient is the one wanted."""
    if kind == "mse":
        return 0.5 * (mu - y).square()
    if kind == "huber":
        return torch.nn.functional.huber_loss(mu, y.expand_as(mu), reduction="none", delta=delta)
    raise ValueError(f"unknown mean loss {kind!r}; allowed: {', '.join(MEAN_LOSSES)}")


def gaussian_nll_critic_loss(
    mu: torch.Tensor,
    sigma: torch.Tensor,
    y_sample: torch.Tensor,
    mean_sigma: torch.Tensor,
    clip_sigmas: float = 3.0,
) -> torch.Tensor:
    """Plain Gaussian negative log-likelihood of the sampled target (clipped to +-c b_i around mu like the
    DSAC-T loss): sum_i mean_B [ log sigma_i + (y_clip - mu_i)^2 / (2 sigma_i^2) ]."""
    mu_d = mu.detach()
    bound = clip_sigmas * mean_sigma.unsqueeze(1)
    y_clip = mu_d + torch.maximum(torch.minimum(y_sample - mu_d, bound), -bound)
    return (sigma.log() + (y_clip - mu).square() / (2.0 * sigma.square())).sum(dim=0).mean()
