"""Runtime benchmark (prints, asserts nothing): camera decode+resize, end-to-end latency, control
jitter, and chunk starvation of the async scheduler against a synchronous baseline.

    .venv/bin/python benchmarks/runtime.py [--quick] [--stack-seconds 25] [--no-stack]

--quick: a smoke run of every part: 5 decodes per size, 5 measured inferences, 20 s of synthetic
clock, and the live stack for 10 s including its start-up: it starts and stops, but on a loaded
2-core machine the policy's figures need ~25 s and print as '?'.

1. decode+resize of a 1280x720 JPEG to the model size: camera_node's path (full decode + the
   model's own resize, model/image_resize.py: the pixels training saw) against a full decode + PIL
   bilinear (what a client would write) and libjpeg-turbo's DCT-scaled decode + resize (faster, but
   a different filter: runtime/image_decode.py says why it is not used), same run.
2. chunk scheduling on a synthetic clock, with inference latencies measured on the demo
   checkpoint here: the InferenceScheduler (async, started early from the measured latency)
   against what users otherwise run, on the same latency draws: LeRobot-style threshold async
   (request when fewer than half the chunk's steps remain), fixed-period async (a request every
   3 policy steps) and synchronous (infer, execute the whole chunk, infer again). Starvations,
   inference count and the observation's age when its actions are used.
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

    def bilinear(w: int, h: int) -> None:
        full = simplejpeg.decode_jpeg(data, colorspace="RGB")
        np.asarray(Image.fromarray(full).resize((w, h), Image.BILINEAR))

    def scaled(w: int, h: int) -> None:
        # libjpeg-turbo decodes at the smallest M/8 scale still >= the target, then resizes
        small = simplejpeg.decode_jpeg(data, colorspace="RGB", min_width=w, min_height=h)
        np.asarray(Image.fromarray(small).resize((w, h), Image.BILINEAR))

    for w, h in ((64, 64), (224, 224), (448, 448)):
        times: dict[str, list[float]] = {"ours": [], "bilinear": [], "scaled": []}
        for _ in range(reps):
            for name, fn in (("ours", decode_jpeg_resized), ("bilinear", bilinear), ("scaled", scaled)):
                t0 = time.perf_counter()
                fn(data, w, h) if name == "ours" else fn(w, h)
                times[name].append(time.perf_counter() - t0)
        o, b, sc = (float(np.median(times[k])) * 1e3 for k in ("ours", "bilinear", "scaled"))
        print(
            f"   -> {w}x{h}: ours (full decode + model resize) {o:.2f} ms; full decode + bilinear {b:.2f} ms "
            f"(ours / it {o / b:.2f}x); DCT-scaled decode + bilinear {sc:.2f} ms (ours / it {o / sc:.2f}x)"
        )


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


TICK = 0.005  # synthetic clock step of the starvation simulation


def simulate_trigger(
    should_start, on_done, draw, seconds: float, horizon: int, dt: float, sync: bool = False
) -> dict[str, float]:
    """One chunking strategy on a synthetic clock. A chunk computed from the observation at time
    `obs` holds steps for obs + i * dt, i < horizon; the newest arrived chunk is in use; the robot
    starves whenever no arrived chunk covers `now`. should_start(now, cover_end) decides when to
    take an observation and start an inference (one at a time); sync=True: the robot waits while
    the policy infers and then runs the whole chunk (cover starts when the chunk arrives)."""
    now, busy_until, obs, cover_end, cur_obs = 0.0, None, 0.0, None, None
    starved, starve_events, ages, infers, was_covered = 0.0, 0, [], 0, False
    while now < seconds:
        if busy_until is not None and now >= busy_until:
            start = now if sync else obs  # synchronous: the chunk's steps start when it arrives
            cover_end, cur_obs, busy_until = start + (horizon - 1) * dt, obs, None
            on_done(now, obs)
        if busy_until is None and should_start(now, cover_end):
            obs, busy_until = now, now + draw()
            infers += 1
        covered = cover_end is not None and now <= cover_end
        if covered:
            ages.append(now - cur_obs)
        elif now > 0.5:  # the first chunk's latency is start-up, not starvation
            starved += TICK
            starve_events += was_covered
        was_covered = covered
        now += TICK
    a = np.asarray(ages) if ages else np.zeros(1)
    return {
        "starvations": starve_events,
        "uncovered_s": starved,
        "inferences": infers,
        "age_p50_ms": float(np.median(a) * 1e3),
        "age_p90_ms": float(np.percentile(a, 90) * 1e3),
    }


def bench_starvation(lat: np.ndarray, seconds: float = 120.0, horizon: int = 10, dt: float = 1 / 15) -> None:
    from atomvla_core.runtime.inference_scheduler import InferenceScheduler, SchedulerConfig

    print(
        f"2) chunk scheduling over {seconds:.0f} s of synthetic clock, {horizon}-step chunks at {1 / dt:.0f} Hz,"
        f" latencies drawn from {len(lat)} measured inferences (p50 {np.median(lat) * 1e3:.1f} ms,"
        f" max {lat.max() * 1e3:.1f} ms); starvation = no chunk covers the current time;"
        " observation age = now - the stamp of the chunk in use"
    )
    for scale in (1.0, 3.0):
        results = {}
        for name in ("ours", "threshold", "fixed_period", "synchronous"):
            rng = np.random.default_rng(0)  # the same latency draws for every strategy

            def draw(rng=rng, scale=scale) -> float:
                return float(rng.choice(lat)) * scale

            if name == "ours":  # InferenceScheduler: starts early from the measured latency
                sched = InferenceScheduler(SchedulerConfig(horizon=horizon, dt=dt, min_steps_between=1, margin=0.05))

                def start(now, cover_end, sched=sched) -> bool:
                    if sched.should_start(now):
                        sched.started(now)
                        return True
                    return False

                def done(now, obs, sched=sched) -> None:
                    sched.finished(now, obs)
            elif name == "threshold":  # LeRobot async client: request when < half the chunk remains
                k = horizon // 2

                def start(now, cover_end, k=k) -> bool:
                    return cover_end is None or (cover_end - now) / dt < k

                def done(now, obs) -> None:
                    pass
            elif name == "fixed_period":  # a new request every 3 policy steps (0.2 s), skipped while busy
                nxt = [0.0]

                def start(now, cover_end, nxt=nxt) -> bool:
                    if now + 1e-9 >= nxt[0]:
                        nxt[0] = now + 3 * dt
                        return True
                    return False

                def done(now, obs) -> None:
                    pass
            else:  # synchronous: infer, execute all N steps, infer again (the robot waits meanwhile)

                def start(now, cover_end) -> bool:
                    return cover_end is None or now > cover_end

                def done(now, obs) -> None:
                    pass

            results[name] = simulate_trigger(start, done, draw, seconds, horizon, dt, sync=name == "synchronous")
        print(f"   latency x{scale:.0f}:")
        for name, r in results.items():
            print(
                f"     {name:13s} starvations {r['starvations']:4d}, uncovered {r['uncovered_s']:6.2f} s,"
                f" inferences {r['inferences']:4d}, observation age at use p50 {r['age_p50_ms']:6.1f} ms"
                f" p90 {r['age_p90_ms']:6.1f} ms"
            )
        base = results["threshold"]
        ours = results["ours"]
        print(
            f"     -> ours vs LeRobot-style threshold: starvations {ours['starvations']} vs {base['starvations']},"
            f" observation age p50 ratio {ours['age_p50_ms'] / max(base['age_p50_ms'], 1e-9):.2f}x,"
            f" inferences ratio {ours['inferences'] / max(base['inferences'], 1):.2f}x"
        )


STACK_QUICK_S = 90.0  # --quick: at most this long, start-up included; it ends once the figures are in
QUICK_CHUNKS = 3  # --quick: the policy's diagnostics have counted this many chunks


def _figures_in(summary) -> bool:
    pol = summary.diagnostics.get("policy_node: inference", {})
    st = summary.diagnostics.get("streamer_node: chunk streamer", {})
    try:
        return bool(st) and int(pol.get("chunks", 0)) >= QUICK_CHUNKS and "obs_to_chunk_p50" in pol
    except ValueError:
        return False


def bench_stack(seconds: float, quick: bool = False) -> None:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from atomvla_ros.tools.launcher import SimRunConfig, run_sim

    what = f"until {QUICK_CHUNKS} chunks (at most {seconds:.0f} s)" if quick else f"for {seconds:.0f} s"
    print(f"3) live stack in sim {what} (atomvla run sim, demo checkpoint)")
    with open(os.devnull, "w") as null:
        s = run_sim(
            SimRunConfig(checkpoint=str(CKPT), duration=seconds, linger=1e9),
            out=null,
            stop_when=_figures_in if quick else None,
        )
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
    missing = [n for n, d in (("policy_node", pol), ("streamer_node", st)) if not d]
    if missing:
        print(
            f"   ('?': no diagnostics from {' and '.join(missing)} within {seconds:g} s, start-up included;"
            " give a longer --stack-seconds)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=f"smoke run; the live stack until {QUICK_CHUNKS} chunks")
    ap.add_argument("--stack-seconds", type=float, default=25.0)
    ap.add_argument("--no-stack", action="store_true", help="skip the live ROS stack part")
    a = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPUs, python {sys.version.split()[0]}")
    if a.quick:
        a.stack_seconds = STACK_QUICK_S
    bench_decode(5 if a.quick else 60)
    bench_starvation(measured_latencies(5 if a.quick else 40), seconds=20.0 if a.quick else 120.0)
    if not a.no_stack:
        bench_stack(a.stack_seconds, quick=a.quick)


if __name__ == "__main__":
    main()
