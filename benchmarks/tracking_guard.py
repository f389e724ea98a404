"""Tracking-guard sizing (prints, asserts nothing): how far the sim's arm joints lag their commands
in closed loop, against the streamer's tracking guard (|feedback - command| above
tracking_error_threshold for tracking_error_cycles consecutive cycles -> controlled stop).

    .venv/bin/python benchmarks/tracking_guard.py [--quick] [--episodes N] [--seed S] [--checkpoint CKPT]

Runs the `eval sim` loop (scheduler -> ChunkStreamer -> SimRobot) on held-out seeds S..S+N-1 for
the scripted expert's chunks (oracle) at 0.05 s and 0.15 s inference delay and for the demo
checkpoint at 0.1 s, recording every control cycle. Per run: the arm tracking error (max over the
12 arm joints) per cycle, p50 / p99 / max, and the largest error held for the guard's whole window
(what the guard would have to tolerate not to trip on a healthy run), the guard's threshold beside
it (headroom = threshold / sustained max) and the episodes it latched.
--quick: 1 episode of at most 4 sim seconds per run.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def sustained_max(err: np.ndarray, window: int) -> float:
    """Largest value that `err` stays at or above for `window` consecutive samples."""
    if len(err) < window:
        return float("nan")
    w = np.lib.stride_tricks.sliding_window_view(err, window)
    return float(w.min(axis=1).max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 episode of at most 4 sim s per run")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--checkpoint", type=Path, default=ROOT / "checkpoints/demo", help="'none' to skip")
    ap.add_argument("--max-duration", type=float, default=30.0)
    a = ap.parse_args()
    if a.quick:
        a.episodes, a.max_duration = 1, 4.0
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from atomvla_core.control import SafetyConfig
    from atomvla_core.cli.parsing import parse_size
    from atomvla_core.eval.policies import sim_policy
    from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim
    from atomvla_core.robot import ARM_INDICES

    torch.set_num_threads(1)
    safety = SafetyConfig()
    thr, cycles = safety.tracking_error_threshold, safety.tracking_error_cycles
    runs = [("oracle", None, 0.05), ("oracle", None, 0.15)]
    if str(a.checkpoint) != "none":
        runs.append(("checkpoint", a.checkpoint, 0.1))
    print(
        f"tracking guard: threshold {thr} rad for {cycles} cycles (SafetyConfig defaults = streamer_node.yaml); "
        f"seeds {a.seed}..{a.seed + a.episodes - 1}, every control cycle recorded"
    )
    print(
        f"{'run':<26} {'cycles':>7} {'err p50':>8} {'p99':>7} {'max':>7} {'sustained':>9} {'headroom':>8} {'latched':>7}  [rad]"
    )
    overall = []
    for kind, ckpt, delay in runs:
        cfg = SimEvalConfig(
            seed=a.seed,
            episodes=a.episodes,
            inference_delay_s=delay,
            max_duration_s=a.max_duration,
            trace_every=1,
            camera_size=parse_size("320x180", "--camera-size") if kind == "checkpoint" else None,
        )
        policy, _, _ = sim_policy(kind, ckpt, cfg, threads=1)
        res = evaluate_in_sim(policy, cfg)
        errs, sustained, latched = [], [], 0
        for e in res.episodes:
            err = np.abs(e.trace_measured[:, ARM_INDICES] - e.trace_command[:, ARM_INDICES]).max(axis=1)
            errs.append(err)
            sustained.append(sustained_max(err, cycles))
            latched += e.end_reason == "tracking_fault"
        allerr = np.concatenate(errs)
        s = float(np.nanmax(sustained))
        overall.append(s)
        name = f"{kind} @ {delay:g} s"
        print(
            f"{name:<26} {len(allerr):>7} {np.median(allerr):>8.4f} {np.quantile(allerr, 0.99):>7.4f} "
            f"{allerr.max():>7.4f} {s:>9.4f} {thr / s:>7.1f}x {latched:>7}"
        )
    print(
        f"largest sustained error over all runs {max(overall):.4f} rad; threshold {thr} rad = "
        f"{thr / max(overall):.1f}x it"
    )


if __name__ == "__main__":
    main()
