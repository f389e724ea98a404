"""SFT data loading: samples/s from a LeRobot v3 dataset, in RAM vs decoded in DataLoader workers
(`train sft --stream`), against the rate a GPU training the 4B config would consume.

    .venv/bin/python benchmarks/dataloader.py                          # a synthetic 3-camera dataset
    .venv/bin/python benchmarks/dataloader.py --dataset runs/demo_data/dataset --cameras head
    .venv/bin/python benchmarks/dataloader.py --quick   # smoke run: 1 small episode, 0 and 1 workers, once

Rows, each over the same random sample indices (a shuffled sampler, like SFT's):
  in RAM           every episode decoded up front (train sft without --stream): the up-front
                   decode time and RAM are printed, then samples/s of indexing into it
  stream, w workers  frames decoded per sample (data/video_frames.py) in w spawned workers,
                   prefetch 2 batches each (w = 0: in the main process)
Each sample is what SFT reads: every camera's frame at t resized to --size, the state and the
action chunk; batches of --batch go through a DataLoader (collation to tensors included, the
policy's tokenizer not: it is the same for every row).
The consumer: steps/s of the 4B config on one H100 estimated as (bf16 peak 989 TFLOP/s x --mfu)
/ (6 x FLOPs per sample, x 4/3 for activation checkpointing), FLOPs from the meta-device
model's parameter counts and the config's token counts (train/memory_plan.py); measure it on a
GPU and pass --gpu-samples-per-s to replace the estimate. Prints medians; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def _synthetic_dataset(root: Path, episodes: int, size: tuple[int, int]) -> Path:
    from atomvla_core.data.export import export_dataset
    from atomvla_core.data.synthetic import write_synthetic_episode

    src = root / "mcap"
    for i in range(episodes):
        write_synthetic_episode(src / f"ep_{i:03d}.mcap", duration_s=4.0, camera_hz=15.0, image_size=size, seed=i)
    export_dataset(src, root / "dataset", progress=False)
    return root / "dataset"


def _collate(samples):
    return {
        "images": {c: torch.from_numpy(np.stack([s.images[c] for s in samples])) for c in samples[0].images},
        "state": torch.from_numpy(np.stack([s.state for s in samples])),
        "actions": torch.from_numpy(np.stack([s.actions for s in samples])),
    }


def _rate(dataset, idx: list[int], batch: int, workers: int, repeats: int) -> float:
    from torch.utils.data import DataLoader, Subset

    rates = []
    for _ in range(repeats):
        loader = DataLoader(
            Subset(dataset, idx),
            batch_size=batch,
            collate_fn=_collate,
            num_workers=workers,
            prefetch_factor=2 if workers else None,
            multiprocessing_context="spawn" if workers else None,
        )
        it = iter(loader)
        next(it)  # worker start-up is paid once per epoch, not per sample
        t, n = time.perf_counter(), 0
        for b in it:
            n += len(b["state"])
        rates.append(n / (time.perf_counter() - t))
    return statistics.median(rates)


def gpu_consumption(mfu: float) -> tuple[float, str]:
    """Samples/s one H100 would train the 4B config at (an estimate; see the module docstring)."""
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.info import meta_policy
    from atomvla_core.train.memory_plan import sequence_lengths

    cfg = get_policy_config("qwen3vl-4b")
    pol = meta_policy(cfg)
    seq = sequence_lengths(cfg)
    n = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    vision, lm, head = n(pol.backbone.vlm.visual), n(pol.backbone.vlm.language_model), n(pol.head)
    repeats = 4  # SFT's default diffusion repeats: the head runs R times per sample
    flops = 6 * (vision * seq["vision"] / 4 + lm * seq["text"] + head * seq["head"] * repeats) * 4 / 3
    rate = 989e12 * mfu / flops
    return rate, f"{flops / 1e12:.1f} TFLOP per sample, {mfu:.0%} MFU of 989 TFLOP/s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: 1 synthetic episode, 16 samples at 64x64, workers 0,1, one repeat",
    )
    ap.add_argument("--dataset", type=Path, help="LeRobot v3 dataset (default: a synthetic one, 3 cameras)")
    ap.add_argument("--cameras", default="", help="comma-separated cameras (default: all in the dataset)")
    ap.add_argument("--size", default="224x224", help="HxW every frame is resized to (the 4B config's input)")
    ap.add_argument("--episodes", type=int, default=8, help="synthetic dataset: episodes (4 s, 15 Hz)")
    ap.add_argument("--samples", type=int, default=160)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--workers", default="0,1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mfu", type=float, default=0.4)
    ap.add_argument("--gpu-samples-per-s", type=float, default=None)
    args = ap.parse_args()
    if args.quick:
        args.episodes, args.samples, args.batch, args.workers, args.repeats = 1, 16, 4, "0,1", 1
        args.size = "64x64"
    torch.set_num_threads(1)
    from atomvla_core.data.lerobot import read_dataset
    from atomvla_core.train.datasets import load_dataset_episodes
    from atomvla_core.train.samples import EpisodeSampleDataset

    h, w = (int(x) for x in args.size.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or _synthetic_dataset(Path(tmp), args.episodes, (320, 180))
        cams = [c for c in args.cameras.split(",") if c] or read_dataset(root, load_images=False).cameras
        t = time.perf_counter()
        eager_eps = load_dataset_episodes(root, cams, image_size=(h, w), progress=False)  # what SFT does
        decode_s = time.perf_counter() - t
        ram = sum(v.nbytes for e in eager_eps for v in e.images.values())
        eager = EpisodeSampleDataset(eager_eps, 10, cams)
        lazy = EpisodeSampleDataset(load_dataset_episodes(root, cams, (h, w), progress=False, stream=True), 10, cams)
        idx = [int(i) for i in np.random.default_rng(0).choice(len(eager), min(args.samples, len(eager)), False)]
        frames = len(eager)
        print(f"dataset {root}: {len(eager_eps)} episodes, {frames} frames, cameras {cams}, frames resized to {h}x{w}")
        need, how = (args.gpu_samples_per_s, "given") if args.gpu_samples_per_s else gpu_consumption(args.mfu)
        print(f"one H100 training qwen3vl-4b consumes ~{need:.0f} samples/s ({how})")
        print(f"{'loader':<22}{'samples/s':>12}{'x one GPU':>12}   notes")
        r = _rate(eager, idx, args.batch, 0, args.repeats)
        print(
            f"{'in RAM':<22}{r:>12.1f}{r / need:>12.2f}   after {decode_s:.1f} s decoding up front, "
            f"{ram / 2**20:.0f} MiB of frames ({ram / frames / 2**10:.0f} KiB per frame)"
        )
        for wk in (int(x) for x in args.workers.split(",")):
            r = _rate(lazy, idx, args.batch, wk, args.repeats)
            print(f"{f'stream, {wk} workers':<22}{r:>12.1f}{r / need:>12.2f}   no frames held in RAM")


if __name__ == "__main__":
    main()
