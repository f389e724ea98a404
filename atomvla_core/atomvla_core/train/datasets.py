"""Training episodes from a LeRobot v3 dataset (atomvla_core.data.lerobot), sized for the policy.

The reader decodes lazily; SFT visits every frame many times, so the episodes are decoded once
and their images resized to the policy's resolution on load (3 cameras at 224x224 are ~450 kB a
frame, instead of ~4 MB at the recorded 1280x720 + 2 x 640x360).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from atomvla_core.data.episode import Episode
from atomvla_core.model.image_resize import resize_to_model


def _resize_frames(frames: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    h, w = hw
    if frames.shape[1:3] == (h, w):
        return frames
    return np.stack([resize_to_model(f, w, h) for f in frames])


def load_dataset_episodes(
    path: str | Path,
    cameras: Sequence[str],
    image_size: tuple[int, int] | None = None,
    progress: bool = True,
    stream: bool = False,
) -> list[Episode]:
    """All episodes of the dataset at `path` with the given cameras, images resized to image_size (H, W).

    stream: keep only states/actions/subtasks in memory; each episode's images are
    LazyVideoFrames (data/video_frames.py) that decode a frame when a sample needs it, in the
    DataLoader's worker processes (--workers)."""
    from tqdm import tqdm

    try:
        from atomvla_core.data.lerobot import read_dataset
    except ImportError as e:  # the data area is optional at import time
        raise RuntimeError(f"the LeRobot v3 reader (atomvla_core.data.lerobot) is unavailable: {e}") from e
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"dataset {path} does not exist (make one with `atomvla dataset export`)")
    lazy = read_dataset(path, cameras=list(cameras), load_images="lazy" if stream else True, size=image_size)
    out = []
    for ep in tqdm(lazy, total=len(lazy), desc="load dataset", unit="episode", disable=not progress):
        if image_size is not None and not stream:
            ep = dataclasses.replace(ep, images={c: _resize_frames(ep.images[c], image_size) for c in cameras})
        out.append(ep)
    if not out:
        raise ValueError(f"dataset {path} holds no episodes")
    return out
