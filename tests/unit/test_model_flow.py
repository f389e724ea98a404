"""Flow matching as method.md states it: interpolation, target, loss, and the Euler sampler."""

from __future__ import annotations

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.model.flow import EulerSampler, flow_matching_loss, interpolate, target_velocity, time_grid


def test_interpolation_endpoints_and_target():
    g = torch.Generator().manual_seed(0)
    a, eps = torch.randn(3, 10, 14, generator=g), torch.randn(3, 10, 14, generator=g)
    torch.testing.assert_close(interpolate(a, eps, torch.zeros(3)), eps)
    torch.testing.assert_close(interpolate(a, eps, torch.ones(3)), a)
    tau = torch.tensor([0.25, 0.5, 0.9])
    torch.testing.assert_close(interpolate(a, eps, tau), (1 - tau)[:, None, None] * eps + tau[:, None, None] * a)
    torch.testing.assert_close(target_velocity(a, eps), a - eps)
    # d x_tau / d tau is the target velocity
    h = 1e-3
    fd = (interpolate(a, eps, tau + h) - interpolate(a, eps, tau)) / h
    torch.testing.assert_close(fd, a - eps, atol=1e-3, rtol=1e-3)
    assert flow_matching_loss(a - eps, a, eps) == 0
    torch.testing.assert_close(flow_matching_loss(a - eps + 0.5, a, eps), torch.tensor(0.25))


def test_time_grid_is_uniform_from_0_to_1():
    torch.testing.assert_close(time_grid(4), torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0]))


@settings(max_examples=25, deadline=None)
@given(K=st.integers(1, 12), seed=st.integers(0, 10_000))
def test_euler_reaches_the_target_of_the_exact_field(K, seed):
    """For one target a, the exact flow field is v(x, tau) = (a - x) / (1 - tau); K Euler steps from any
    noise land exactly on a (the last step has dt = 1 - tau_{K-1})."""
    g = torch.Generator().manual_seed(seed)
    a, eps = torch.randn(2, 5, 14, generator=g), torch.randn(2, 5, 14, generator=g)
    out = EulerSampler()(lambda x, tau: (a - x) / (1 - tau)[:, None, None], eps, K, return_chain=True)
    torch.testing.assert_close(out.actions, a, atol=1e-4, rtol=1e-4)
    assert out.chain.shape == (2, K + 1, 5, 14)
    torch.testing.assert_close(out.chain[:, 0], eps)
    # every intermediate point lies on the straight path x_tau_k = (1 - tau_k) eps + tau_k a
    for k, tau in enumerate(out.taus[:-1]):
        torch.testing.assert_close(out.chain[:, k], interpolate(a, eps, tau.expand(2)), atol=1e-4, rtol=1e-4)


def test_euler_passes_the_grid_times_and_a_constant_field_moves_by_its_velocity():
    seen = []

    def field(x, tau):
        seen.append(float(tau[0]))
        return torch.full_like(x, 2.0)

    out = EulerSampler()(field, torch.zeros(1, 3, 2), 4)
    assert seen == [0.0, 0.25, 0.5, 0.75]
    torch.testing.assert_close(out.actions, torch.full((1, 3, 2), 2.0))
    assert out.chain is None and out.log_probs is None
