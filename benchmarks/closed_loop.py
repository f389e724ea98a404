"""Closed-loop success in the sim on held-out layouts: oracle vs privileged vs the VLA checkpoint.

    .venv/bin/python benchmarks/closed_loop.py [--quick] [--episodes N] [--seed S] [--checkpoint CKPT] [--privileged DIR]

Every policy runs the same `eval sim` loop (InferenceScheduler -> ChunkStreamer with the safety
envelope -> SimRobot, success check) on seeds S..S+N-1 (default 1000.., held out from training):
  oracle      the scripted expert's own plan as chunks: the ceiling of the execution path
  privileged  DiT head on ground-truth object poses (scripts/train_privileged.py; --privileged DIR,
              default runs/priv_ckpt when it exists): control without the perception problem
  checkpoint  the VLA (default checkpoints/demo), images rendered at --camera-size
The inference delay is fixed (--inference-delay, default 0.05 s) so the three see the same timing;
the measured predict wall times are reported beside it. Prints success k/n with the Wilson 95 %
interval, episode wall time (median) and inference latency p50/p90; ratios are against the oracle.
--quick: a smoke run, 1 episode per policy of at most 4 sim seconds (no success expected).
Prints, does not assert. A policy whose checkpoint recorded training on an eval seed is refused
(as `eval sim` does); --allow-train-seeds evaluates it anyway.
"""

from __future__ import annotations

import argparse
import os
import statistics
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 episode of at most 4 sim s per policy")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument(
        "--checkpoint", type=Path, default=ROOT / "checkpoints/demo", help="VLA checkpoint ('none' to skip)"
    )
    ap.add_argument(
        "--privileged", type=Path, default=None, help="privileged checkpoint (default runs/priv_ckpt if present)"
    )
    ap.add_argument("--inference-delay", type=float, default=0.05)
    ap.add_argument("--max-duration", type=float, default=30.0)
    ap.add_argument("--camera-size", default="320x180", help="WIDTHxHEIGHT rendered for the VLA")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest for the tiny models)")
    ap.add_argument("--allow-train-seeds", action="store_true")
    a = ap.parse_args()
    if a.quick:
        a.episodes, a.max_duration = 1, 4.0
    os.environ.setdefault("MUJOCO_GL", "egl")

    import numpy as np
    import torch

    from atomvla_core.cli.parsing import parse_size
    from atomvla_core.eval.policies import sim_policy
    from atomvla_core.eval.errors import EvalInputError
    from atomvla_core.eval.metrics import wilson_interval
    from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim

    torch.set_num_threads(a.threads)
    priv = a.privileged or (ROOT / "runs/priv_ckpt" if (ROOT / "runs/priv_ckpt/config.json").is_file() else None)
    runs: list[tuple[str, str, Path | None]] = [("oracle", "oracle", None)]
    if priv is not None:
        runs.append(("privileged", "privileged", priv))
    if str(a.checkpoint) != "none":
        runs.append(("checkpoint", f"checkpoint ({a.checkpoint.name})", a.checkpoint))
    base = dict(seed=a.seed, episodes=a.episodes, inference_delay_s=a.inference_delay, max_duration_s=a.max_duration)
    print(
        f"closed loop: seeds {a.seed}..{a.seed + a.episodes - 1}, inference delay {a.inference_delay:g} s fixed, "
        f"max {a.max_duration:g} s, torch threads {a.threads}, privileged: {priv or 'none (train: scripts/train_privileged.py)'}"
    )
    print(
        f"{'policy':<24} {'success':>8} {'rate':>6} {'Wilson 95 %':>14} {'vs oracle':>9} {'ep wall s':>9} "
        f"{'lat p50 ms':>10} {'lat p90 ms':>10} {'sim s/ep':>8}"
    )
    oracle_rate = None
    for kind, name, ckpt in runs:
        cfg = SimEvalConfig(
            **base, camera_size=parse_size(a.camera_size, "--camera-size") if kind == "checkpoint" else None
        )
        try:
            policy, label, warnings = sim_policy(
                kind, ckpt, cfg, allow_train_seeds=a.allow_train_seeds, threads=a.threads
            )
        except EvalInputError as e:
            print(f"{name:<24} skipped: {e}")
            continue
        for w in warnings:
            print(f"{'':<24} warning: {w}")
        res = evaluate_in_sim(policy, cfg, checkpoint=label)
        k, n = sum(e.success for e in res.episodes), len(res.episodes)
        lo, hi = wilson_interval(k, n)
        lat = [x * 1e3 for e in res.episodes for x in e.latencies_s]
        p50, p90 = np.percentile(lat, [50, 90]) if lat else (float("nan"),) * 2
        rate = k / n
        oracle_rate = rate if kind == "oracle" else oracle_rate
        ratio = f"{rate / oracle_rate:9.2f}" if oracle_rate else f"{'-':>9}"
        print(
            f"{name:<24} {f'{k}/{n}':>8} {100 * rate:5.0f}% {f'{100 * lo:.0f}-{100 * hi:.0f} %':>14} {ratio} "
            f"{statistics.median(e.wall_s for e in res.episodes):9.2f} {p50:10.2f} {p90:10.2f} "
            f"{statistics.mean(e.duration_s for e in res.episodes):8.1f}"
        )
        fails = [f"{e.seed}:{e.end_reason}" for e in res.episodes if not e.success]
        if fails:
            print(f"{'':<24} failed: {', '.join(fails)}")


if __name__ == "__main__":
    main()
