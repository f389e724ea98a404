"""The Flow-SDE sampler of GRPO: Gaussian step log-probs, preserved marginals, KL, advantages."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import stats

from atomvla_core.model.flow import EulerSampler
from atomvla_core.train.grpo_sde import (
    FlowSDESampler,
    chain_log_probs,
    chain_step_means,
    gaussian_step_kl,
    group_advantages,
    grpo_loss,
    sde_mean,
    sde_std,
    step_stds,
)

# A 1-D flow whose exact velocity is known: data a ~ 0.4 N(-1.5, 0.3^2) + 0.6 N(1.0, 0.3^2).
MEANS, WEIGHTS, SD = torch.tensor([-1.5, 1.0]), torch.tensor([0.4, 0.6]), 0.3


def exact_velocity(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """E[a - eps | x_tau = x] for x_tau = (1 - tau) eps + tau a (per mixture component, then mixed)."""
    t = tau.view(-1, *([1] * (x.ndim - 1)))[..., None]
    mu, var = t * MEANS, (1 - t) ** 2 + t**2 * SD**2
    xx = x[..., None]
    w = torch.softmax(torch.log(WEIGHTS) - 0.5 * (xx - mu) ** 2 / var - 0.5 * torch.log(var), dim=-1)
    return (w * (MEANS + (t * SD**2 - (1 - t)) / var * (xx - mu))).sum(-1)


def _mlp_velocity(seed: int = 0):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(2 * 3 + 1, 32), torch.nn.Tanh(), torch.nn.Linear(32, 2 * 3))

    def v(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        return net(torch.cat([x.flatten(1), tau[:, None]], 1)).view_as(x)

    return net, v


def test_step_log_probs_equal_torch_normal():
    _, v = _mlp_velocity()
    K, a = 6, 0.7
    noise = torch.randn(5, 2, 3, generator=torch.Generator().manual_seed(1))
    res = FlowSDESampler(a)(v, noise, K, generator=torch.Generator().manual_seed(2))
    assert res.chain.shape == (5, K + 1, 2, 3) and res.step_log_probs.shape == (5, K)
    dt = 1.0 / K
    with torch.no_grad():
        for k in range(K):
            tau = k / K
            x = res.chain[:, k]
            mean = sde_mean(x, v(x, torch.full((5,), tau)), tau, dt, a)
            std = float(sde_std(tau, dt, a)) * math.sqrt(dt)
            ref = torch.distributions.Normal(mean, std).log_prob(res.chain[:, k + 1]).flatten(1).sum(1)
            assert torch.allclose(res.step_log_probs[:, k], ref, rtol=1e-5, atol=1e-4)
        # recomputing from the stored chain (what the GRPO loss does) gives the same numbers
        again = chain_log_probs(chain_step_means(v, res.chain, a), res.chain, a)
    assert torch.allclose(again, res.step_log_probs, rtol=1e-5, atol=1e-4)
    assert torch.allclose(res.log_probs, res.step_log_probs.sum(1))
    assert torch.equal(res.actions, res.chain[:, -1])


def test_noise_schedule_is_finite_and_vanishes_at_the_data_end():
    s = step_stds(10, 0.7)
    assert torch.isfinite(s).all() and (s > 0).all()
    assert s[0] > s[5] > s[-1]  # most noise early, almost none on the last step
    with pytest.raises(ValueError, match="EulerSampler"):
        FlowSDESampler(0.0)(exact_velocity, torch.zeros(2, 1), 4)


def test_sde_marginals_match_the_ode_on_a_toy_flow():
    n, K = 4000, 50
    ode = EulerSampler()(exact_velocity, torch.randn(n, 1, generator=torch.Generator().manual_seed(0)), K).actions
    sde = FlowSDESampler(0.7)(
        exact_velocity,
        torch.randn(n, 1, generator=torch.Generator().manual_seed(1)),
        K,
        generator=torch.Generator().manual_seed(2),
    ).actions
    rng = np.random.default_rng(3)
    data = MEANS.numpy()[rng.choice(2, n, p=WEIGHTS.numpy())] + SD * rng.normal(size=n)
    ode, sde = ode.flatten().numpy(), sde.flatten().numpy()
    assert stats.ks_2samp(sde, ode).pvalue > 0.01
    assert stats.ks_2samp(sde, data).pvalue > 0.01
    assert abs(sde.mean() - data.mean()) < 0.06 and abs(sde.std() - data.std()) < 0.06
    # Control: the same noise injected without the score correction does not keep the marginals.
    x, g, dt = torch.randn(n, 1, generator=torch.Generator().manual_seed(1)), torch.Generator().manual_seed(2), 1.0 / K
    for k in range(K):
        std = float(sde_std(k / K, dt, 0.7)) * math.sqrt(dt)
        x = x + dt * exact_velocity(x, torch.full((n,), k / K)) + std * torch.randn(x.shape, generator=g)
    assert stats.ks_2samp(x.flatten().numpy(), ode).pvalue < 1e-6


def test_kl_closed_form():
    means = torch.randn(3, 4, 2, 5)
    assert torch.equal(gaussian_step_kl(means, means.clone(), 0.7), torch.zeros(3))
    ref = means + 0.1
    var = step_stds(4, 0.7) ** 2
    expect = (0.1**2 * 10 / (2 * var)).sum()  # 10 elements per step
    assert torch.allclose(gaussian_step_kl(means, ref, 0.7), expect.expand(3), rtol=1e-4)
    # it is the KL of the Gaussian transitions: check one step against torch.distributions
    k = 1
    std = float(step_stds(4, 0.7)[k])
    kl_t = (
        torch.distributions.kl_divergence(
            torch.distributions.Normal(means[:, k], std), torch.distributions.Normal(ref[:, k], std)
        )
        .flatten(1)
        .sum(1)
    )
    assert torch.allclose(kl_t, torch.full((3,), float(0.1**2 * 10 / (2 * var[k]))), rtol=1e-4)


def test_group_advantages_and_loss():
    r = torch.tensor([[1.0, 2.0, 3.0, 4.0], [5.0, 5.0, 5.0, 5.0]])
    a = group_advantages(r)
    assert torch.allclose(a[0].mean(), torch.tensor(0.0), atol=1e-6)
    assert torch.allclose(a[0].std(unbiased=False), torch.tensor(1.0), atol=1e-3)
    assert torch.equal(a[1], torch.zeros(4))  # no spread in the group: no signal
    logp = torch.tensor([0.5, -0.5], requires_grad=True)
    loss, pg, kl = grpo_loss(logp, torch.tensor([1.0, -1.0]), torch.tensor([0.2, 0.4]), kl_weight=0.5)
    assert torch.isclose(pg, torch.tensor(-0.5)) and torch.isclose(kl, torch.tensor(0.3))
    assert torch.isclose(loss, torch.tensor(-0.5 + 0.15))
    loss.backward()
    assert torch.allclose(logp.grad, torch.tensor([-0.5, 0.5]))  # raises log pi of the better candidate
