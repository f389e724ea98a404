"""Offline-eval input pipeline: bag read + observation rebuild (messages/s, model excluded) against
reading the same file with the `rosbags` library.

    .venv/bin/python benchmarks/eval.py [--quick] [--seconds S] [--width W --height H]

The bag is a synthetic teleop episode in the recorder's format (3 JPEG cameras at 30 Hz, joint
feedback at 200 Hz, commands at 30 Hz); it is also rewritten with rosbags' own writer. Measured on
both files (median of --repeats):
  ours  rebuild     plan_episode + iter_frame_sets: timeline, synced state/action, every policy-rate
                    camera frame decoded to RGB (what `atomvla eval bag` feeds the policy)
  ours  timeline    plan_episode only (no pixel decoding)
  ours  read+decode BagReader.iter_messages + CDR decode of every message
  ours  read        BagReader.iter_messages (bytes only)
  rosbags read+deserialize / read   AnyReader.messages (+ deserialize, every message)
Rates are bag messages / wall second. Ratios > 1: ours is faster. Prints, does not assert.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path


def _rate(fn, n_msgs: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return n_msgs / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short bag, one repeat")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.repeats = 3.0, 1

    from atomvla_core.data.extract import plan_episode
    from atomvla_core.data.mcap_reader import BagReader
    from atomvla_core.data.synthetic import write_synthetic_episode
    from atomvla_core.eval.rosbags_io import copy_with_rosbags, read_with_rosbags

    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory(prefix="atomvla_bench_eval_") as tmp:
        ours = write_synthetic_episode(
            Path(tmp) / "ep.mcap", duration_s=a.seconds, image_size=(a.width, a.height), joint_hz=200.0
        ).path
        theirs = copy_with_rosbags(ours, Path(tmp) / "ep_rosbags")
        n = sum(1 for _ in BagReader(ours).iter_messages())
        size = ours.stat().st_size / 1e6
        print(
            f"bag: {a.seconds:g} s, {n} messages, {size:.1f} MB (3 cameras {a.width}x{a.height} @30 Hz, joints @200 Hz); "
            f"median of {a.repeats}"
        )

        def rebuild(p):
            plan = plan_episode(p)
            for _ in plan.iter_frame_sets():
                pass

        def read_decode(p):
            r = BagReader(p)
            for m in r.iter_messages():
                r.decode(m)

        def read(p):
            for _ in BagReader(p).iter_messages():
                pass

        frames = len(plan_episode(ours))
        rows = []
        for name, p in (("ours.mcap (our writer)", ours), ("rosbags.mcap (rosbags writer)", theirs)):
            r = {
                "rebuild": _rate(lambda p=p: rebuild(p), n, a.repeats),
                "timeline": _rate(lambda p=p: plan_episode(p), n, a.repeats),
                "read+decode": _rate(lambda p=p: read_decode(p), n, a.repeats),
                "read": _rate(lambda p=p: read(p), n, a.repeats),
                "rb read+deser": _rate(lambda p=p: read_with_rosbags(p, deserialize=True), n, a.repeats),
                "rb read": _rate(lambda p=p: read_with_rosbags(p, deserialize=False), n, a.repeats),
            }
            rows.append((name, r))
        print(f"observation rebuild yields {frames} frames at 15 Hz ({3 * frames} JPEG decodes)")
        print(
            f"{'file':32s} {'ours rebuild':>13s} {'ours timeline':>14s} {'ours rd+dec':>12s} {'ours read':>11s} "
            f"{'rosbags rd+deser':>17s} {'rosbags read':>13s}   [msgs/s]"
        )
        for name, r in rows:
            print(
                f"{name:32s} {r['rebuild']:13.0f} {r['timeline']:14.0f} {r['read+decode']:12.0f} {r['read']:11.0f} "
                f"{r['rb read+deser']:17.0f} {r['rb read']:13.0f}"
            )
        print("ratios vs rosbags on the same file (>1: ours faster):")
        for name, r in rows:
            print(
                f"  {name:32s} rebuild / rosbags read+deserialize = {r['rebuild'] / r['rb read+deser']:.2f}; "
                f"timeline / rosbags read+deserialize = {r['timeline'] / r['rb read+deser']:.2f}; "
                f"read+decode / read+deserialize = {r['read+decode'] / r['rb read+deser']:.2f}; "
                f"read / read = {r['read'] / r['rb read']:.2f}"
            )


if __name__ == "__main__":
    main()
