"""Demonstration data: recorder throughput with real nodes, and MCAP read/extract against rosbags.

    .venv/bin/python benchmarks/data.py [--quick] [--record-s 15] [--width 1280 --height 720] [--camera-hz 30] [--joint-hz 500]

--quick: a smoke run of both parts: 2 s recorded at 320x180 after 1 s of settling, reads timed once.

1. Recorder: `python -m atomvla_ros.recorder_node` and tests/integration/data_publisher.py (3 JPEG
   cameras, ~160 kB frames at 1280x720; arm + gripper feedback of both sides at --joint-hz;
   commands at 30 Hz) run as separate processes on loopback, with the deployment's Fast DDS profile
   (docker/fastdds_shm.xml: 32 MiB shared-memory segment; --fastdds-profile '' for the defaults). One episode of --record-s seconds is
   recorded through the Trigger services. Printed: messages/s and MB/s into the file, drops
   (recorder queue full), publisher sequence gaps (DDS-level loss seen by the recorder), the
   largest writer-queue depth seen on /diagnostics, and the recorder's CPU use.
2. Reading the recorded file (median of --repeats), messages per wall second:
     ours    read                BagReader.iter_messages (bytes)
     ours    read+decode         + CDR decode of every message (fast codecs)
     ours    plan (extract)      plan_episode: timeline, 14-D state/action, camera selection
     rosbags read / read+deserialize   AnyReader.messages (+ deserialize every message)
   and the ratios ours / rosbags (> 1: ours is faster); plus full extraction (images decoded at
   15 Hz) in frames/s. Prints, does not assert.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PUBLISHER = ROOT / "tests" / "integration" / "data_publisher.py"


def _median_rate(fn, n: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return n / statistics.median(times)


def record(tmp: Path, args) -> Path:
    import psutil
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    name = "recorder_bench"
    rec_log = open(tmp / "recorder.log", "wb")
    rec = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "atomvla_ros.recorder_node",
            "--ros-args",
            "-r",
            f"__node:={name}",
            "-p",
            f"out_dir:={tmp / 'episodes'}",
            "-p",
            "diagnostics_period_s:=0.5",
        ],
        stdout=rec_log,
        stderr=subprocess.STDOUT,
    )
    pub = subprocess.Popen(
        [
            sys.executable,
            str(PUBLISHER),
            "--duration",
            str(args.record_s + 12),
            "--width",
            str(args.width),
            "--height",
            str(args.height),
            "--camera-hz",
            str(args.camera_hz),
            "--joint-hz",
            str(args.joint_hz),
            "--counts",
            str(tmp / "counts.json"),
            "--wait-subscribers",
            "15",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    rclpy.init()
    node = rclpy.create_node("data_bench")
    diag: dict[str, str] = {}
    max_queue = [0]

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.hardware_id.strip("/") == name:
                diag.clear()
                diag.update({kv.key: kv.value for kv in st.values})
                max_queue[0] = max(max_queue[0], int(diag.get("queue_depth", 0)))

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    clients = {s: node.create_client(Trigger, f"/{name}/{s}") for s in ("start", "stop_success")}
    for c in clients.values():
        if not c.wait_for_service(timeout_sec=30):
            raise RuntimeError(f"recorder did not come up; see {tmp / 'recorder.log'}")

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)

    def call(s: str):
        fut = clients[s].call_async(Trigger.Request())
        rclpy.spin_until_future_complete(node, fut, timeout_sec=60)
        return fut.result()

    spin(args.settle_s)  # publishers discovered, rates settled
    proc = psutil.Process(rec.pid)
    proc.cpu_percent(None)
    res = call("start")
    t0 = time.monotonic()
    spin(args.record_s)
    cpu = proc.cpu_percent(None)
    last = dict(diag)
    res = call("stop_success")
    wall = time.monotonic() - t0
    print(f"recorder: {res.message}")
    node.destroy_node()
    rclpy.shutdown()
    for p in (pub, rec):
        p.send_signal(signal.SIGINT)
    for p in (pub, rec):
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
    rec_log.close()

    from atomvla_core.data.mcap_reader import BagReader

    path = sorted((tmp / "episodes").glob("*.mcap"))[-1]
    r = BagReader(path)
    counts = {ch.topic: r.message_counts.get(cid, 0) for cid, ch in r.channels.items()}
    n = sum(counts.values())
    pubc = json.loads((tmp / "counts.json").read_text()) if (tmp / "counts.json").exists() else {}
    drops = sum(int(v) for k, v in last.items() if k.startswith("drops "))
    gaps = sum(int(v) for k, v in last.items() if k.startswith("seq_gaps "))
    cams = [t for t in counts if "camera" in t]
    joints = [t for t in counts if t.startswith("/hdas/feedback")]
    print(
        f"recorded {wall:.1f} s: {n} messages ({n / wall:.0f} msg/s), {path.stat().st_size / 1e6:.1f} MB "
        f"({path.stat().st_size / 1e6 / wall:.1f} MB/s), {len(r.chunks)} chunks"
    )
    print(
        f"  cameras: {[round(counts[t] / wall, 1) for t in cams]} Hz (target {args.camera_hz}); "
        f"joint feedback: {[round(counts[t] / wall) for t in joints]} Hz (target {args.joint_hz:.0f})"
    )
    if pubc:
        print(
            f"  publisher: {json.dumps({k: round(v / pubc['elapsed_s']) for k, v in pubc['counts'].items() if 'feedback_arm_left' in k or 'camera_head' in k})} msg/s over its run, "
            f"JPEG {statistics.median(pubc['jpeg_bytes']) / 1e3:.0f} kB"
        )
    by_topic = {k.removeprefix("seq_gaps "): int(v) for k, v in last.items() if k.startswith("seq_gaps ") and int(v)}
    print(
        f"  drops (writer queue full): {drops}   publisher sequence gaps (DDS loss): {gaps}"
        + (f" {by_topic}" if by_topic else "")
        + f"   max writer queue: {max_queue[0]}   recorder CPU: {cpu:.0f} % of one core"
    )
    return path


def read_bench(path: Path, repeats: int) -> None:
    from rosbags.highlevel import AnyReader

    from atomvla_core.data.extract import extract_episode, plan_episode
    from atomvla_core.data.mcap_reader import BagReader

    r = BagReader(path)
    n = sum(r.message_counts.values())

    def ours_read():
        for _ in BagReader(path).iter_messages():
            pass

    def ours_decode():
        rd = BagReader(path)
        for m in rd.iter_messages():
            rd.decode(m)

    def theirs_read():
        with AnyReader([path]) as ar:
            for _ in ar.messages():
                pass

    def theirs_decode():
        with AnyReader([path]) as ar:
            for con, _t, raw in ar.messages():
                ar.deserialize(raw, con.msgtype)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rates = {
            "ours read": _median_rate(ours_read, n, repeats),
            "ours read+decode": _median_rate(ours_decode, n, repeats),
            "ours plan (extract)": _median_rate(lambda: plan_episode(path), n, repeats),
            "rosbags read": _median_rate(theirs_read, n, repeats),
            "rosbags read+deserialize": _median_rate(theirs_decode, n, repeats),
        }
    size = path.stat().st_size / 1e6
    print(f"read {path.name}: {n} messages, {size:.0f} MB (median of {repeats})")
    for k, v in rates.items():
        print(f"  {k:28s} {v:10.0f} msg/s")
    print(f"  ratio read          ours/rosbags = {rates['ours read'] / rates['rosbags read']:.2f}")
    print(f"  ratio read+decode   ours/rosbags = {rates['ours read+decode'] / rates['rosbags read+deserialize']:.2f}")
    print(
        f"  ratio plan/extract vs rosbags read+deserialize = {rates['ours plan (extract)'] / rates['rosbags read+deserialize']:.2f}"
    )
    t = time.perf_counter()
    ep = extract_episode(path)
    dt = time.perf_counter() - t
    px = sum(v.shape[1] * v.shape[2] for v in ep.images.values())
    print(
        f"  full extraction (15 Hz, {len(ep.images)} cameras decoded, {px / 1e6:.1f} Mpx per frame): "
        f"{len(ep) / dt:.1f} frames/s ({len(ep)} frames in {dt:.1f} s)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 s recorded at 320x180, one read repeat")
    ap.add_argument("--record-s", type=float, default=15.0)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    ap.add_argument("--camera-hz", type=float, default=30.0)
    ap.add_argument("--joint-hz", type=float, default=500.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--file", type=Path, default=None, help="skip recording; benchmark reading this MCAP")
    ap.add_argument(
        "--fastdds-profile",
        default=str(ROOT / "docker" / "fastdds_shm.xml"),
        help="Fast DDS XML profile for all processes ('' = Fast DDS defaults)",
    )
    args = ap.parse_args()
    args.settle_s = 4.0
    if args.quick:
        args.record_s, args.width, args.height, args.repeats, args.settle_s = 2.0, 320, 180, 1, 1.0
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.fastdds_profile and Path(args.fastdds_profile).is_file():
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = args.fastdds_profile
    else:
        os.environ.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    print(
        f"Fast DDS profile: {os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE', 'defaults (512 KiB shared-memory segment)')}"
    )
    with tempfile.TemporaryDirectory(prefix="atomvla_data_bench_") as d:
        path = args.file or record(Path(d), args)
        read_bench(path, args.repeats)


if __name__ == "__main__":
    main()
