"""Frames of a LeRobot v3 episode decoded on access, one at a time: `frames[t]` seeks the mp4 to the
keyframe before frame t and decodes forward to it (h264 with the exporter's GOP of one second:
at most fps - 1 extra frames per access).

What makes a dataset larger than RAM trainable: SFT with `--stream` holds only states, actions
and subtasks in memory, and DataLoader workers decode the frames each batch needs (each worker
process opens its own containers, kept in a small per-process LRU). The exact alternative, decoding
every episode up front (train/datasets.py without --stream), is faster per sample but needs
frames x cameras x H x W x 3 bytes of RAM.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

MAX_OPEN = 8  # containers kept open per process (one per camera file in use)


class _Containers:
    """Per-process LRU of open PyAV containers (never shared across a fork: keyed by pid)."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.open: OrderedDict[str, object] = OrderedDict()

    def get(self, path: str):
        import av

        if self.pid != os.getpid():  # a forked worker: the parent's handles are not ours
            self.pid, self.open = os.getpid(), OrderedDict()
        c = self.open.pop(path, None)
        if c is None:
            c = av.open(path)
            c.streams.video[0].thread_type = "SLICE"  # one frame at a time: frame threads only add latency
        self.open[path] = c
        while len(self.open) > MAX_OPEN:
            _, old = self.open.popitem(last=False)
            old.close()  # type: ignore[attr-defined]
        return c


_CONTAINERS = _Containers()


class LazyVideoFrames:
    """`(T, H, W, 3)` uint8 frames of one camera of one episode, decoded per index.

    `size`: (H, W) to resize each frame to (the policy's input), or None for the stored size."""

    def __init__(
        self, path: str | Path, from_timestamp: float, fps: float, length: int, shape: tuple[int, int, int],
        size: tuple[int, int] | None = None,
    ) -> None:  # fmt: skip
        self.path, self.t0, self.fps, self.length = str(path), float(from_timestamp), float(fps), int(length)
        h, w, c = shape
        self.size = size
        self.shape = (self.length, *(size if size is not None else (h, w)), c)
        self.dtype = np.dtype(np.uint8)
        self.ndim = 4  # what Episode checks of an image array

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, t: int) -> np.ndarray:
        if not isinstance(t, (int, np.integer)):
            raise TypeError(f"LazyVideoFrames takes one frame index, got {type(t).__name__}")
        t = int(t) + (self.length if t < 0 else 0)
        if not 0 <= t < self.length:
            raise IndexError(f"frame {t} out of range (episode has {self.length})")
        c = _CONTAINERS.get(self.path)
        s = c.streams.video[0]
        target = self.t0 + t / self.fps
        half = 0.5 / self.fps
        c.seek(max(0, int((target - half) / s.time_base)), stream=s, backward=True, any_frame=False)
        for f in c.decode(s):
            if float(f.pts * s.time_base) < target - half:
                continue
            img = f.to_ndarray(format="rgb24")
            if self.size is not None:
                from atomvla_core.model.image_resize import resize_to_model

                img = resize_to_model(img, self.size[1], self.size[0])
            return img
        raise IndexError(f"{self.path}: no frame at {target:.3f} s (frame {t} of an episode from {self.t0:.3f} s)")

    def __array__(self, dtype=None) -> np.ndarray:  # np.asarray(frames): decode all (tests, small data)
        out = np.stack([self[t] for t in range(self.length)])
        return out if dtype is None else out.astype(dtype)
