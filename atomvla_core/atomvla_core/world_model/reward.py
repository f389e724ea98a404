"""The subgoal reward of method.md, for K candidate chunks of one demonstration state.

  z_hat  = W(J(O_t), a~_{t:t+N})               (predicted latent after the chunk)
  E_sub  = | z_hat - J(O_b(t)) |               (subgoal: first frame after the current subtask)
  E_goal = | z_hat - J(O_{T-1}) |              (final goal: last frame of the same episode)
  D      = | a~ - a* |                         (deviation from the expert chunk a*_{t:t+N})
  r      = -(lambda_sub E_sub + lambda_goal E_goal + alpha D),   defaults 0.3 / 0.4 / 0.3

Normalisation (our choice; the paper writes plain L1 norms). Every term is a MEAN absolute
error per element, not a sum:
  - E_sub and E_goal average over all tokens x latent channels. The latents are layer-normalised
    (encoder.py), so each element has unit scale: identical frames give 0, unrelated frames about
    2/sqrt(pi) ~ 1.1.
  - D averages over the N steps x 14 joints of |a~ - a*| / std_j, where std_j is the per-joint
    std of the world model's training data (JointNormalization): D is in normalised joint units,
    so a radian of an arm joint and a unit of the 0..100 gripper count alike, and a deviation of
    one data std per element gives D ~ 0.8.
Both are therefore O(1) and the weights mean what they say. With sums the latent terms would
grow with resolution and camera count (256 x 1024 elements per camera at 256 px) and D with the
chunk size, and the 0.3/0.4/0.3 weights would be meaningless. Sums are the means times these
constant element counts, so the ranking of the K candidates of a state (and hence GRPO's
group-normalised advantages) is the same as with sums up to a re-weighting of the three terms.

b(t): the first frame after the subtask covering t ends (end_frame + 1, clipped to T-1); in the
last subtask, or in an episode without subtask annotations, b(t) = T-1 (the goal frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from atomvla_core.data.episode import Episode


@dataclass(frozen=True)
class RewardWeights:
    lambda_sub: float = 0.3
    lambda_goal: float = 0.4
    alpha: float = 0.3

    def __post_init__(self) -> None:
        for k in ("lambda_sub", "lambda_goal", "alpha"):
            if getattr(self, k) < 0:
                raise ValueError(f"reward weight {k} must be >= 0, got {getattr(self, k)}")


def subgoal_frame(episode: Episode, t: int) -> int:
    """b(t) from the episode's subtask annotations."""
    T = len(episode)
    if not 0 <= t < T:
        raise IndexError(f"frame {t} outside the episode (0..{T - 1})")
    i = episode.subtask_index(t)
    if i < 0 or i == len(episode.subtasks) - 1:
        return T - 1
    return min(episode.subtasks[i].end_frame + 1, T - 1)


@dataclass(frozen=True)
class StateTargets:
    """What the reward needs about one demonstration state (episode frame t)."""

    z_t: torch.Tensor  # (P, D) J(O_t) (float16 views into the episode's cached latents)
    z_sub: torch.Tensor  # (P, D) J(O_b(t))
    z_goal: torch.Tensor  # (P, D) J(O_{T-1})
    state: torch.Tensor  # (14,) s_t, raw units
    expert: torch.Tensor  # (N, 14) a*_{t:t+N}, raw units
    t: int = 0
    subgoal: int = 0


def state_targets(episode: Episode, latents: torch.Tensor, t: int, horizon: int) -> StateTargets:
    """latents: the episode's encodings (T, P, D), e.g. from LatentCache.get(episode)."""
    if latents.shape[0] != len(episode):
        raise ValueError(f"latents cover {latents.shape[0]} frames but the episode has {len(episode)}")
    b = subgoal_frame(episode, t)
    return StateTargets(
        z_t=latents[t],
        z_sub=latents[b],
        z_goal=latents[-1],
        state=torch.as_tensor(episode.state[t], dtype=torch.float32),
        expert=torch.as_tensor(episode.action_chunk(t, horizon), dtype=torch.float32),
        t=t,
        subgoal=b,
    )


@dataclass(frozen=True)
class RewardTerms:
    e_sub: torch.Tensor
    e_goal: torch.Tensor
    deviation: torch.Tensor
    reward: torch.Tensor


def reward_terms(
    z_hat: torch.Tensor,
    z_sub: torch.Tensor,
    z_goal: torch.Tensor,
    chunks: torch.Tensor,
    expert: torch.Tensor,
    joint_std: torch.Tensor | np.ndarray,
    weights: RewardWeights = RewardWeights(),
) -> RewardTerms:
    """Pure formula. z_hat (..., P, D); z_sub, z_goal broadcastable to it; chunks (..., N, 14) and
    expert broadcastable, raw units; joint_std (14,). Every output has shape (...)."""
    std = torch.as_tensor(joint_std, dtype=chunks.dtype, device=chunks.device)
    e_sub = (z_hat - z_sub).abs().mean(dim=(-2, -1))
    e_goal = (z_hat - z_goal).abs().mean(dim=(-2, -1))
    dev = ((chunks - expert).abs() / std).mean(dim=(-2, -1)).to(e_sub.device)
    r = -(weights.lambda_sub * e_sub + weights.lambda_goal * e_goal + weights.alpha * dev)
    return RewardTerms(e_sub=e_sub, e_goal=e_goal, deviation=dev, reward=r)


class SubgoalReward:
    """Scores candidate chunks with a LatentWorldModel; every call is one batched predictor pass."""

    def __init__(self, world_model, weights: RewardWeights = RewardWeights()) -> None:
        self.wm = world_model
        self.weights = weights

    @torch.no_grad()
    def score(self, targets: list[StateTargets], chunks: torch.Tensor) -> RewardTerms:
        """chunks (B, K, N, 14) raw units, one row of K candidates per state -> terms of shape (B, K)."""
        B, K = chunks.shape[:2]
        if len(targets) != B:
            raise ValueError(f"{len(targets)} states but chunks for {B}")
        dev = next(self.wm.predictor.parameters()).device
        z0 = torch.stack([s.z_t for s in targets]).to(dev, torch.float32)  # (B, P, D)
        st = torch.stack([s.state for s in targets]).to(dev)
        flat = chunks.reshape(B * K, *chunks.shape[2:]).to(dev, torch.float32)
        z_hat = self.wm.predict_end(
            z0[:, None].expand(-1, K, -1, -1).reshape(B * K, *z0.shape[1:]),
            st[:, None].expand(-1, K, -1).reshape(B * K, -1),
            flat,
        ).view(B, K, *z0.shape[1:])
        z_sub = torch.stack([s.z_sub for s in targets]).to(dev, torch.float32)[:, None]
        z_goal = torch.stack([s.z_goal for s in targets]).to(dev, torch.float32)[:, None]
        expert = torch.stack([s.expert for s in targets]).to(dev, torch.float32)[:, None]
        return reward_terms(z_hat, z_sub, z_goal, flat.view(chunks.shape), expert, self.wm.norm.std, self.weights)

    def score_one(self, target: StateTargets, chunks: torch.Tensor) -> RewardTerms:
        """K candidates (K, N, 14) of one state -> terms of shape (K,)."""
        t = self.score([target], chunks[None])
        return RewardTerms(*(x[0] for x in (t.e_sub, t.e_goal, t.deviation, t.reward)))
