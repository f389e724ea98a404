"""World-model diagnostics: validation L1 and reward ranking accuracy.

Ranking accuracy: for demonstration states t, the expert chunk a* is compared with P perturbed
chunks of the same state, a* + delta. delta ramps from 0 at the first step to a random offset
o ~ N(0, sigma^2) (normalised joint units, times the per-joint std) at the last step, so every
perturbed chunk starts where the robot is, like a plausible policy sample that drifts. The
accuracy is the fraction of (expert, perturbed) pairs the reward orders correctly (ties count
half; chance = 0.5). Two figures:
  - `ranking_acc`: the full reward r. D alone already prefers the expert (D(a*) = 0), so this is
    high for any world model; it shows the latent terms do not overturn D.
  - `ranking_acc_latent`: r with alpha = 0 (E_sub and E_goal only). This is the world model's own
    figure: a predictor that ignores the actions ties every pair (0.5).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from atomvla_core.data.episode import Episode
from atomvla_core.world_model.losses import world_model_losses
from atomvla_core.world_model.reward import RewardWeights, SubgoalReward, state_targets
from atomvla_core.world_model.samples import all_states, make_batch


@torch.no_grad()
def validation_l1(
    wm, episodes: list[Episode], latents: list[torch.Tensor], max_states: int = 512, batch_size: int = 64, seed: int = 0
) -> dict[str, float]:
    """Mean L1 per element on held-out states (teacher forcing, rollout, final step, copy baseline)."""
    index = all_states(episodes)
    if not index:
        return {}
    rng = np.random.default_rng(seed)
    if len(index) > max_states:
        index = [index[i] for i in rng.choice(len(index), max_states, replace=False)]
    sums = {"val_l1_teacher_forcing": 0.0, "val_l1_rollout": 0.0, "val_l1_final": 0.0, "val_l1_copy_baseline": 0.0}
    n = 0
    for s in range(0, len(index), batch_size):
        part = index[s : s + batch_size]
        l = world_model_losses(wm, make_batch(episodes, latents, part, wm.config.predictor))
        for k, v in zip(sums, (l.teacher_forcing, l.rollout, l.rollout_final, l.copy_baseline), strict=True):
            sums[k] += float(v) * len(part)
        n += len(part)
    return {k: v / n for k, v in sums.items()}


def perturbed_chunks(
    expert: torch.Tensor, joint_std: np.ndarray, n: int, sigma: float, rng: np.random.Generator
) -> torch.Tensor:
    """(N, 14) expert -> (n, N, 14): a ramped random offset of sigma per-joint stds at the last step."""
    N = expert.shape[0]
    ramp = torch.linspace(1.0 / N, 1.0, N)[None, :, None]
    offset = torch.as_tensor(rng.normal(0.0, sigma, (n, 1, expert.shape[1])) * joint_std, dtype=expert.dtype)
    return expert[None] + ramp * offset


def _pair_accuracy(r: torch.Tensor) -> torch.Tensor:
    """r (B, 1+P) with the expert in column 0 -> fraction of pairs ranked correctly, ties = 1/2."""
    diff = r[:, :1] - r[:, 1:]
    return ((diff > 0).float() + 0.5 * (diff == 0).float()).mean()


@torch.no_grad()
def ranking_accuracy(
    wm,
    episodes: list[Episode],
    latents: list[torch.Tensor],
    n_states: int = 128,
    n_perturbed: int = 8,
    sigma: float = 1.0,
    weights: RewardWeights = RewardWeights(),
    seed: int = 0,
    batch_states: int = 16,
) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    index = all_states(episodes)
    if not index:
        return {}
    picks = [index[i] for i in rng.choice(len(index), min(n_states, len(index)), replace=False)]
    full = SubgoalReward(wm, weights)
    latent_only = SubgoalReward(wm, replace(weights, alpha=0.0))
    acc_full, acc_lat, n = 0.0, 0.0, 0
    for s in range(0, len(picks), batch_states):
        part = picks[s : s + batch_states]
        targets = [state_targets(episodes[e], latents[e], t, wm.horizon) for e, t in part]
        cands = torch.stack(
            [
                torch.cat([tg.expert[None], perturbed_chunks(tg.expert, wm.norm.std, n_perturbed, sigma, rng)])
                for tg in targets
            ]
        )
        acc_full += float(_pair_accuracy(full.score(targets, cands).reward)) * len(part)
        acc_lat += float(_pair_accuracy(latent_only.score(targets, cands).reward)) * len(part)
        n += len(part)
    return {"ranking_acc": acc_full / n, "ranking_acc_latent": acc_lat / n, "ranking_states": n, "ranking_sigma": sigma}
