"""Training / validation samples of the world model: (episode, frame t) -> predictor inputs and targets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from atomvla_core.data.episode import Episode
from atomvla_core.world_model.config import PredictorConfig


@dataclass(frozen=True)
class ChunkBatch:
    frames: torch.Tensor  # (B, M+1, P, D) latents of frames t, t+g, ..., t+N (clipped to T-1)
    state: torch.Tensor  # (B, 14) s_t, raw units
    chunk: torch.Tensor  # (B, N, 14) a_{t:t+N}, raw units (last action repeats past the end)


def frame_indices(t: int, T: int, cfg: PredictorConfig) -> np.ndarray:
    """Block boundaries t + j*g, j = 0..M; past the end the last frame repeats (the robot holds)."""
    return np.minimum(t + cfg.block_len * np.arange(cfg.num_blocks + 1), T - 1)


def make_batch(
    episodes: list[Episode], latents: list[torch.Tensor], index: list[tuple[int, int]], cfg: PredictorConfig
) -> ChunkBatch:
    frames, states, chunks = [], [], []
    for e, t in index:
        ep, z = episodes[e], latents[e]
        frames.append(z[torch.as_tensor(frame_indices(t, len(ep), cfg))])
        states.append(torch.as_tensor(ep.state[t], dtype=torch.float32))
        chunks.append(torch.as_tensor(ep.action_chunk(t, cfg.horizon), dtype=torch.float32))
    return ChunkBatch(torch.stack(frames).float(), torch.stack(states), torch.stack(chunks))


def all_states(episodes: list[Episode]) -> list[tuple[int, int]]:
    """Every (episode, frame) pair that starts a chunk."""
    return [(e, t) for e, ep in enumerate(episodes) for t in range(len(ep))]


def split_episodes(n: int, val_fraction: float, seed: int = 0) -> tuple[list[int], list[int]]:
    """Hold out whole episodes (frames of one episode are strongly correlated)."""
    if n < 2 or val_fraction <= 0:
        return list(range(n)), []
    perm = np.random.default_rng(seed).permutation(n)
    n_val = min(n - 1, max(1, int(round(n * val_fraction))))
    return sorted(perm[n_val:].tolist()), sorted(perm[:n_val].tolist())
