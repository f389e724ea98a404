"""Flow-SDE sampling for GRPO: Gaussian denoising steps with tractable log-probabilities.

The policy's flow (model/flow.py): x_tau = (1 - tau) eps + tau a, tau from 0 (noise) to 1 (data),
velocity v = E[a - eps | x_tau]. The Euler ODE gives no log pi. As in Flow-GRPO / pi-RL Flow-SDE we
sample instead from the SDE with the same marginals p_tau:

    dx = [v + (g^2 / 2) score(x, tau)] dtau + g dW,     score = -(x - tau v) / (1 - tau)

(Fokker-Planck: the g^2/2 score drift cancels the diffusion, so p_tau is unchanged for any g.) We use
Flow-GRPO's noise schedule written in our time, g(tau)^2 = a^2 (1 - tau) / tau, with the noise
level a = `noise_level` (0 gives back the ODE). Then (g^2/2) score = -a^2 (x - tau v) / (2 tau):
finite at tau -> 1 (g -> 0 cancels the data-end singularity of the score), and at tau = 0 the
1/tau is clamped to 1/dt (Flow-GRPO does the same with sigma_max = sigma_1). Euler-Maruyama step k:

    x_{k+1} ~ N(mu_k, sigma_k^2 dt),  mu_k = x_k + dt [v - a^2 (x_k - tau_k v) / (2 tau_k')],
    sigma_k = a sqrt((1 - tau_k) / tau_k'),  tau_k' = max(tau_k, dt)

log pi(chain) = sum_k log N(x_{k+1}; mu_k, sigma_k^2 dt) (summed over the chunk's elements too), and
the per-step KL between two such policies on the same x_k is sum ||mu - mu_ref||^2 / (2 sigma_k^2 dt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from atomvla_core.model.flow import SampleResult, time_grid

VelocityFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]  # (x (B, ...), tau (B,)) -> v


def sde_std(tau: float | torch.Tensor, dt: float, noise_level: float) -> torch.Tensor:
    """sigma_k (the SDE's g at tau_k); the step's standard deviation is sigma_k * sqrt(dt)."""
    tau = torch.as_tensor(tau, dtype=torch.float32)
    return noise_level * torch.sqrt((1 - tau) / torch.clamp(tau, min=dt))


def sde_mean(
    x: torch.Tensor, v: torch.Tensor, tau: float | torch.Tensor, dt: float, noise_level: float
) -> torch.Tensor:
    """mu_k = x + dt [v - a^2 (x - tau v) / (2 max(tau, dt))]."""
    tau = torch.as_tensor(tau, dtype=x.dtype, device=x.device)
    return x + dt * (v - noise_level**2 * (x - tau * v) / (2 * torch.clamp(tau, min=dt)))


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor | float) -> torch.Tensor:
    """log N(x; mean, std^2) summed over every dim but the first (one value per batch row)."""
    std = torch.as_tensor(std, dtype=x.dtype, device=x.device)
    lp = -((x - mean) ** 2) / (2 * std**2) - torch.log(std) - 0.5 * math.log(2 * math.pi)
    return lp.flatten(1).sum(1) if lp.ndim > 1 else lp


@dataclass(frozen=True)
class FlowSDESampler:
    """A model.flow.Sampler: K Euler-Maruyama steps of the marginal-preserving SDE.
    Always returns the chain (B, K+1, ...) and log_probs (B,) = sum of the per-step log-densities;
    `step_log_probs` (B, K) is kept too (on the result as .step_log_probs)."""

    noise_level: float = 0.7

    def __post_init__(self) -> None:
        if self.noise_level < 0:
            raise ValueError(f"noise_level must be >= 0, got {self.noise_level}")

    def __call__(
        self,
        velocity_fn: VelocityFn,
        noise: torch.Tensor,
        num_steps: int,
        *,
        return_chain: bool = True,
        generator: torch.Generator | None = None,
        step_noise: torch.Tensor | None = None,
    ) -> SampleResult:
        """step_noise (K, *noise.shape): the standard-normal draws of every step, if the caller
        pre-draws them (GRPO does, so a run is the same for any number of processes)."""
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        if step_noise is not None and step_noise.shape != (num_steps, *noise.shape):
            raise ValueError(f"step_noise must have shape {(num_steps, *noise.shape)}, got {tuple(step_noise.shape)}")
        if self.noise_level == 0:
            raise ValueError("noise_level 0 is the deterministic ODE (no log-probabilities); use EulerSampler")
        taus = time_grid(num_steps, device=noise.device)
        dt = 1.0 / num_steps
        x = noise.float()
        chain, step_lp = [x], []
        for k in range(num_steps):
            tau = float(taus[k])
            v = velocity_fn(x, taus[k].expand(x.shape[0])).float()
            mu = sde_mean(x, v, tau, dt, self.noise_level)
            std = float(sde_std(tau, dt, self.noise_level)) * math.sqrt(dt)
            if step_noise is not None:
                eps = step_noise[k].to(x.device, torch.float32)
            else:
                eps = torch.randn(x.shape, generator=generator, dtype=torch.float32).to(x.device)
            x = mu + std * eps
            step_lp.append(gaussian_log_prob(x, mu, std))
            chain.append(x)
        lp = torch.stack(step_lp, dim=1)
        res = SampleResult(actions=x, chain=torch.stack(chain, dim=1), taus=taus, log_probs=lp.sum(1))
        res.step_log_probs = lp  # type: ignore[attr-defined]
        return res


def chain_step_means(velocity_fn: VelocityFn, chain: torch.Tensor, noise_level: float) -> torch.Tensor:
    """mu_theta(x_k) for every step of stored chains (B, K+1, ...) -> (B, K, ...); differentiable."""
    K = chain.shape[1] - 1
    dt = 1.0 / K
    taus = time_grid(K, device=chain.device)
    mus = []
    for k in range(K):
        x = chain[:, k]
        v = velocity_fn(x, taus[k].expand(x.shape[0])).float()
        mus.append(sde_mean(x, v, taus[k], dt, noise_level))
    return torch.stack(mus, dim=1)


def step_stds(num_steps: int, noise_level: float, device: torch.device | str | None = None) -> torch.Tensor:
    """(K,) standard deviation of each step, sigma_k sqrt(dt)."""
    dt = 1.0 / num_steps
    taus = time_grid(num_steps, device=device)[:-1]
    return sde_std(taus, dt, noise_level).to(device) * math.sqrt(dt)


def chain_log_probs(means: torch.Tensor, chain: torch.Tensor, noise_level: float) -> torch.Tensor:
    """Per-step log N(x_{k+1}; mu_k, sigma_k^2 dt): means (B, K, ...) from chain_step_means -> (B, K)."""
    B, K = means.shape[:2]
    std = step_stds(K, noise_level, chain.device).view(1, K, *([1] * (means.ndim - 2)))
    lp = -((chain[:, 1:] - means) ** 2) / (2 * std**2) - torch.log(std) - 0.5 * math.log(2 * math.pi)
    return lp.reshape(B, K, -1).sum(-1)


def gaussian_step_kl(means: torch.Tensor, ref_means: torch.Tensor, noise_level: float) -> torch.Tensor:
    """KL(pi || pi_ref) of the chain's steps in closed form: sum_k ||mu - mu_ref||^2 / (2 sigma_k^2 dt) -> (B,)."""
    B, K = means.shape[:2]
    var = step_stds(K, noise_level, means.device).view(1, K, *([1] * (means.ndim - 2))) ** 2
    return ((means - ref_means) ** 2 / (2 * var)).reshape(B, -1).sum(-1)


def group_advantages(rewards: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """(B, K) rewards -> advantages normalised within each state's group of K candidates."""
    mean = rewards.mean(dim=1, keepdim=True)
    std = rewards.std(dim=1, keepdim=True, unbiased=False)
    return (rewards - mean) / (std + eps)


def grpo_loss(
    log_probs: torch.Tensor, advantages: torch.Tensor, kl: torch.Tensor, kl_weight: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """-mean(A log pi) + lambda mean(KL); all (B*K,) or (B, K). Returns (loss, policy term, kl term)."""
    pg = -(advantages.detach() * log_probs).mean()
    kl_term = kl.mean()
    return pg + kl_weight * kl_term, pg, kl_term
