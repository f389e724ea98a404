"""V-JEPA 2-AC training losses: L1 teacher forcing + L1 autoregressive rollout (means per element)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from atomvla_core.world_model.samples import ChunkBatch


@dataclass(frozen=True)
class WorldModelLosses:
    teacher_forcing: torch.Tensor  # mean |W(z_j, a_j, s_j) - z_{j+1}| over all blocks, teacher-forced
    rollout: torch.Tensor  # mean |rollout_j - z_{j+1}| over all blocks, fed its own predictions
    rollout_final: torch.Tensor  # mean |z_hat_{t+N} - z_{t+N}| (what the reward uses), no grad
    copy_baseline: torch.Tensor  # mean |z_t - z_{t+N}|: the error of predicting "nothing changes"


def world_model_losses(wm, batch: ChunkBatch) -> WorldModelLosses:
    dev = next(wm.predictor.parameters()).device
    frames = batch.frames.to(dev)
    s = wm.norm.normalize(batch.state.to(dev))
    a = wm.norm.normalize(batch.chunk.to(dev))
    actions, states = wm.predictor.split_chunk(s, a)
    target = frames[:, 1:]
    tf_pred = wm.predictor(frames[:, :-1], actions, states)
    tf = (tf_pred - target).abs().mean()
    roll = wm.predictor.rollout(frames[:, 0], actions, states, first=tf_pred[:, 0])
    ro = (roll - target).abs().mean()
    with torch.no_grad():
        final = (roll[:, -1] - target[:, -1]).abs().mean()
        copy = (frames[:, 0] - target[:, -1]).abs().mean()
    return WorldModelLosses(tf, ro, final, copy)
