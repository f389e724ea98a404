"""Training episodes from a LeRobot v3 dataset (atomvla_core.data.lerobot), sized for the policy.

The reader decodes lazily; SFT visits every frame many times, so the episodes are decoded once
and their images resized to the policy's resolution on load (3 cameras at 224x224 are ~450 kB a
frame, instead of ~4 MB at the recorded 1280x720 + 2 x 640x360).

Frame cache: the decoded, resized frames of a dataset are kept on disk as one memory-mapped
uint8 array per camera, keyed by the dataset's content (a hash of every file in it), the cameras
and the size. A second run (a resumed one, the next stage, another world size) maps them instead
of decoding the videos again, and processes on one machine share one copy through the page cache
instead of each holding its own. Location: $ATOMVLA_CACHE/frames (default ~/.cache/atomvla/frames);
delete a folder there to drop its dataset; `cache=False` bypasses it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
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


def cache_root() -> Path:
    return Path(os.environ.get("ATOMVLA_CACHE", Path.home() / ".cache" / "atomvla")) / "frames"


def dataset_fingerprint(path: str | Path) -> str:
    """A hash of every file of the dataset (relative path, size, bytes): the frame cache's key."""
    h = hashlib.blake2b(digest_size=16)
    root = Path(path)
    for f in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(f"{f.relative_to(root).as_posix()}\0{f.stat().st_size}\0".encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def _cache_dir(path: Path, cameras: Sequence[str], image_size: tuple[int, int] | None) -> Path:
    size = "native" if image_size is None else f"{image_size[0]}x{image_size[1]}"
    return cache_root() / f"{dataset_fingerprint(path)}-{'+'.join(cameras)}-{size}"


def _from_cache(path: Path, cameras: Sequence[str], where: Path) -> list[Episode] | None:
    from atomvla_core.data.lerobot import read_dataset

    try:
        index = json.loads((where / "index.json").read_text())
        lengths = [int(n) for n in index["lengths"]]
        frames = {c: np.load(where / f"{c}.npy", mmap_mode="r") for c in cameras}
    except (OSError, ValueError, KeyError, TypeError):
        return None
    episodes = list(read_dataset(path, cameras=list(cameras), load_images=False))
    if [len(e) for e in episodes] != lengths or any(len(frames[c]) != sum(lengths) for c in cameras):
        return None  # a cache that does not fit: decode again
    starts = np.concatenate([[0], np.cumsum(lengths)])
    return [
        dataclasses.replace(ep, images={c: frames[c][starts[i] : starts[i + 1]] for c in cameras})
        for i, ep in enumerate(episodes)
    ]


def _build_cache(
    path: Path, cameras: Sequence[str], image_size: tuple[int, int] | None, where: Path, progress: bool
) -> None:
    """Decode the dataset one episode at a time straight into the cache's memory-mapped arrays
    (memory: one episode, not the dataset: 1100 demos at 96x160 are 10 GB)."""
    from tqdm import tqdm

    from atomvla_core.data.lerobot import read_dataset

    lengths = [len(e) for e in read_dataset(path, cameras=list(cameras), load_images=False)]
    if not lengths:
        raise ValueError(f"dataset {path} holds no episodes")
    where.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{where.name}.", dir=where.parent))
    try:
        arrays: dict[str, np.memmap] = {}
        start = 0
        lazy = read_dataset(path, cameras=list(cameras), load_images=True, size=image_size)
        for i, ep in enumerate(
            tqdm(lazy, total=len(lengths), desc="load dataset", unit="episode", disable=not progress)
        ):
            for c in cameras:
                f = ep.images[c] if image_size is None else _resize_frames(ep.images[c], image_size)
                if c not in arrays:
                    arrays[c] = np.lib.format.open_memmap(
                        tmp / f"{c}.npy", mode="w+", dtype=np.uint8, shape=(sum(lengths), *f.shape[1:])
                    )
                if len(f) != lengths[i] or f.shape[1:] != arrays[c].shape[1:]:
                    raise ValueError(f"{path}: episode {i} camera {c}: frames {f.shape} do not fit the others")
                arrays[c][start : start + len(f)] = f
            start += lengths[i]
        for a in arrays.values():
            a.flush()
        del arrays
        (tmp / "index.json").write_text(json.dumps({"lengths": lengths}))
        try:
            os.rename(tmp, where)  # atomic; another process may have written it first
        except OSError:
            pass
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _CacheLock:
    """One process per machine builds a dataset's cache; the others (DDP ranks) wait and map it."""

    def __init__(self, where: Path) -> None:
        self.path = where.with_name(where.name + ".lock")

    def __enter__(self) -> "_CacheLock":
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w")
        fcntl.flock(self._f, fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc) -> None:
        self._f.close()  # releases the lock


def load_dataset_episodes(
    path: str | Path,
    cameras: Sequence[str],
    image_size: tuple[int, int] | None = None,
    progress: bool = True,
    stream: bool = False,
    cache: bool = True,
) -> list[Episode]:
    """All episodes of the dataset at `path` with the given cameras, images resized to image_size (H, W),
    from the frame cache when it holds them (module docstring), decoded (and then cached) otherwise.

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
    where = _cache_dir(path, cameras, image_size) if cache and not stream else None
    if where is not None:
        try:
            with _CacheLock(where):
                cached = _from_cache(path, cameras, where) if (where / "index.json").is_file() else None
                if cached is None:
                    shutil.rmtree(where, ignore_errors=True)  # one that did not fit
                    _build_cache(path, cameras, image_size, where, progress)
                    cached = _from_cache(path, cameras, where)
            if cached:
                return cached
        except OSError as e:  # a read-only or full cache folder: decode into memory instead
            import warnings

            warnings.warn(f"frame cache {where} unusable ({e}); decoding the dataset into memory", stacklevel=2)
    lazy = read_dataset(path, cameras=list(cameras), load_images="lazy" if stream else True, size=image_size)
    out = []
    for ep in tqdm(lazy, total=len(lazy), desc="load dataset", unit="episode", disable=not progress):
        if image_size is not None and not stream:
            ep = dataclasses.replace(ep, images={c: _resize_frames(ep.images[c], image_size) for c in cameras})
        out.append(ep)
    if not out:
        raise ValueError(f"dataset {path} holds no episodes")
    return out
