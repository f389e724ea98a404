"""Flow matching exactly as method.md states it, and the samplers that integrate the learned field.

Training: eps ~ N(0, I), tau ~ U(0, 1), x_tau = (1 - tau) eps + tau a, target v = a - eps,
loss = || A_phi(x_tau, tau) - (a - eps) ||^2 (mean over batch, chunk and action dims).
Inference: a^(0) ~ N(0, I); a^(k+1) = a^(k) + (1/K) A_phi(a^(k), tau_k), tau_k = k / K.

A sampler is any callable (velocity_fn, noise, num_steps, ...) -> SampleResult. The model exposes
its field as velocity_fn(x, tau) with the observation already bound, so an SDE sampler for GRPO
(Flow-GRPO style: Gaussian steps N(mu_theta(x_k), sigma_k^2 dt) with per-step log-densities)
plugs in next to EulerSampler without touching the model: it returns the chain and log_probs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import torch

VelocityFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x (B,N,A), tau (B,)) -> v (B,N,A)


def interpolate(actions: torch.Tensor, noise: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """x_tau = (1 - tau) eps + tau a; tau broadcasts over the trailing (N, A) dims."""
    t = tau.reshape(tau.shape + (1,) * (actions.ndim - tau.ndim))
    return (1 - t) * noise + t * actions


def target_velocity(actions: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    return actions - noise


def flow_matching_loss(predicted_velocity: torch.Tensor, actions: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    return torch.mean((predicted_velocity.float() - target_velocity(actions, noise).float()) ** 2)


def time_grid(num_steps: int, device: torch.device | str | None = None) -> torch.Tensor:
    """tau_0 = 0 < tau_1 < ... < tau_K = 1, uniform (dt = 1/K)."""
    return torch.linspace(0.0, 1.0, num_steps + 1, device=device)


@dataclass
class SampleResult:
    actions: torch.Tensor  # (B, N, A) the final a^(K), normalised units
    chain: torch.Tensor | None = None  # (B, K+1, N, A) a^(0..K) when asked for
    taus: torch.Tensor | None = None  # (K+1,) the time grid
    log_probs: torch.Tensor | None = None  # (B,) sum of per-step log-densities (stochastic samplers only)


class Sampler(Protocol):
    def __call__(
        self,
        velocity_fn: VelocityFn,
        noise: torch.Tensor,
        num_steps: int,
        *,
        return_chain: bool = False,
        generator: torch.Generator | None = None,
    ) -> SampleResult: ...


class EulerSampler:
    """The deterministic ODE sampler of method.md (K explicit Euler steps from a^(0) = noise)."""

    def __call__(
        self,
        velocity_fn: VelocityFn,
        noise: torch.Tensor,
        num_steps: int,
        *,
        return_chain: bool = False,
        generator: torch.Generator | None = None,
    ) -> SampleResult:
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        taus = time_grid(num_steps, device=noise.device)
        dt = 1.0 / num_steps
        x = noise.float()
        chain = [x] if return_chain else None
        for k in range(num_steps):
            tau = taus[k].expand(x.shape[0])
            x = x + dt * velocity_fn(x, tau).float()
            if chain is not None:
                chain.append(x)
        return SampleResult(actions=x, chain=torch.stack(chain, dim=1) if chain else None, taus=taus)
