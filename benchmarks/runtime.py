"""Runtime benchmark (prints, asserts nothing): camera decode+resize, end-to-end latency, control
jitter, and chunk starvation of the async scheduler against a synchronous baseline.

    .venv/bin/python benchmarks/runtime.py [--stack-seconds 25] [--no-stack]

1. decode+resize of a 1280x720 JPEG to the model size: scaled libjpeg-turbo decode (ours) vs a
   full-size decode + resize (baseline), same run.
2. starvation on a synthetic clock, with inference latencies measured on the demo checkpoint
   here: the InferenceScheduler (async, started early from the measured latency) vs the
   synchronous baseline (infer, execute the whole chunk, infer again).
3. the live stack in the MuJoCo sim (atomvla run sim) for a while: camera stamp -> chunk
   latency, the streamer's control-period p99 with the policy running.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import simplejpeg
from PIL import Image

REPO = Path(__file__).resolve().parents[1]
CKPT = REPO / "checkpoints" / "demo"


def bench_decode(reps: int = 60) -> None:
    from atomvla_core.runtime.image_decode import decode_jpeg_resized

    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:720, 0:1280]
    img = np.stack([x % 256, y % 256, (x + y) % 256], -1).astype(np.uint8)
    img = np.clip(img.astype(int) + rng.integers(-20, 20, img.shape), 0, 255).astype(np.uint8)
    data = simplejpeg.encode_jpeg(img, quality=85, colorspace="RGB")
    print(f"1) camera decode + resize, 1280x720 JPEG ({len(data) / 1e3:.0f} kB), median of {reps}")
    for w, h in ((64, 64), (224, 224), (448, 448)):
        ours, base = [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            decode_jpeg_resized(data, w, h)
            t1 = time.perf_counter()
            full = simplejpeg.decode_jpeg(data, colorspace="RGB")
            np.asarray(Image.fromarray(full).resize((w, h), Image.BILINEAR))
            t2 = time.perf_counter()
            ours.append(t1 - t0)
            base.append(t2 - t1)
        o, b = np.median(ours) * 1e3, np.median(base) * 1e3
        print(f"   -> {w}x{h}: scaled decode {o:.2f} ms, full decode + resize {b:.2f} ms, ratio {b / o:.2f}x")


def measured_latencies(n: int = 40) -> np.ndarray:
    import torch

    from atomvla_core.model.checkpoint import load_policy

    torch.set_num_threads(1)
    policy = load_policy(str(CKPT))
    h, w = policy.config.backbone.image_size
    imgs = {c: np.zeros((h, w, 3), np.uint8) for c in policy.config.backbone.cameras}
    out = []
    for i in range(n + 3):
        t0 = time.perf_counter()
        policy.predict_chunk(imgs, np.zeros(14), "put the red cube into the bowl", "Pick up the red cube")
        if i >= 3:
            out.append(time.perf_counter() - t0)
    return np.asarray(out)


def bench_starvation(lat: np.ndarray, seconds: float = 120.0, horizon: int = 10, dt: float = 1 / 15) -> None:
    from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig

    rng = np.random.default_rng(0)
    print(
        f"2) starvation over {seconds:.0f} s of synthetic clock, 10-step chunks at 15 Hz, latencies drawn from"
        f" {len(lat)} measured inferences (p50 {np.median(lat) * 1e3:.1f} ms, max {lat.max() * 1e3:.1f} ms)"
    )
    for scale in (1.0, 3.0):
        draws = lambda scale=scale: float(rng.choice(lat)) * scale  # noqa: E731
        # async: scheduler on a 5 ms tick, observation taken when an inference starts
        s = InferenceScheduler(SchedulerConfig(horizon=horizon, dt=dt, min_steps_between=1, margin=0.05))
        now, done_at, obs, uncovered = 0.0, None, None, 0.0
        cover_end = None
        while now < seconds:
            if s.busy and now >= done_at:
                s.finished(now, obs)
                cover_end = obs + (horizon - 1) * dt
            if not s.busy and s.should_start(now):
                s.started(now)
                obs, done_at = now, now + draws()
            if cover_end is not None and now > cover_end:
                uncovered += 0.005
            now += 0.005
        # synchronous: infer, then execute all N steps, then infer again (the robot waits meanwhile)
        t, sync_starv, sync_wait = 0.0, 0, 0.0
        while t < seconds:
            L = draws()
            t += L
            sync_starv += 1
            sync_wait += L
            t += horizon * dt
        print(
            f"   latency x{scale:.0f}: async {s.starvations} starvations / {s.chunks} chunks, {uncovered:.2f} s uncovered;"
            f" synchronous {sync_starv} waits, {sync_wait:.1f} s standing still"
            + (
                f" -> ratio {sync_starv / s.starvations:.1f}x more stalls synchronous"
                if s.starvations
                else " -> async never stalled"
            )
        )


def bench_stack(seconds: float) -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from atomvla_ros.launcher import SimRunConfig, run_sim

    print(f"3) live stack in sim for {seconds:.0f} s (atomvla run sim, demo checkpoint)")
    with open(os.devnull, "w") as null:
        s = run_sim(SimRunConfig(checkpoint=str(CKPT), duration=seconds, linger=1e9), out=null)
    pol = s.diagnostics.get("policy_node: inference", {})
    st = s.diagnostics.get("streamer_node: chunk streamer", {})
    print(
        f"   camera stamp -> chunk published: p50 {pol.get('obs_to_chunk_p50', '?')}, p90 {pol.get('obs_to_chunk_p90', '?')}"
        f" (+ <= 10 ms until the streamer's next cycle uses it); inference p50 {pol.get('latency_p50', '?')}"
    )
    print(
        f"   control loop with the policy running: period mean {st.get('period_mean_ms', '?')} ms,"
        f" p99 {st.get('period_p99_ms', '?')} ms, max {st.get('period_max_ms', '?')} ms (target 10 ms)"
    )
    print(
        f"   chunks {pol.get('chunks', '?')}, policy-side starvations {pol.get('starvations', '?')}, watchdog stops {st.get('watchdog_stops', '?')}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stack-seconds", type=float, default=25.0)
    ap.add_argument("--no-stack", action="store_true", help="skip the live ROS stack part")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    bench_decode()
    bench_starvation(measured_latencies())
    if not a.no_stack:
        bench_stack(a.stack_seconds)


if __name__ == "__main__":
    main()
