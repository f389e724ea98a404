"""Feedback intake benchmark (prints, asserts nothing): what four vendor-rate joint feedback topics
cost a node that needs only the newest state at its own rate.

    .venv/bin/python benchmarks/feedback_intake.py [--quick] [--rate 400] [--seconds 8] [--repeats 3]

A publisher process sends the R1 Lite's four feedback topics (arm and gripper, both sides) at
--rate Hz each, as the vendor drivers (and the shim) do. The consumer is a node with a 100 Hz
timer that reads the newest 14-D state, like streamer_node's control cycle, measured two ways in
the same run against the same publisher:
  - callbacks (baseline, what an rclpy node does by default): one subscription callback per
    message, keeping the latest;
  - LatestReader (atomvla_ros.latest_reader, what the nodes use): the timer takes the newest
    sample of each topic; nothing is dispatched per message.
Printed per method (median over repeats): consumer CPU (core fraction), messages handled per
second, and the timer's period p50 / p99 / max.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

import numpy as np

SIDES = ("left", "right")


def _topics():
    from atomvla_ros import topics

    return [topics.feedback_arm(s) for s in SIDES] + [topics.feedback_gripper(s) for s in SIDES]


def publisher(rate: float, seconds: float) -> None:
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    from atomvla_ros import topics

    rclpy.init()
    node = rclpy.create_node("bench_feedback_publisher")
    pubs = [node.create_publisher(JointState, t, topics.VENDOR_QOS) for t in _topics()]
    sizes = [6, 6, 1, 1]
    k = 0

    def tick() -> None:
        nonlocal k
        k += 1
        stamp = node.get_clock().now().to_msg()
        for p, n in zip(pubs, sizes, strict=True):
            m = JointState(position=[0.001 * k] * n, velocity=[0.0] * n)
            m.header.stamp = stamp
            p.publish(m)

    node.create_timer(1.0 / rate, tick)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException, RCLError):
        pass  # the consumer is done and stopped us (SIGINT may land inside a publish)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def consume(method: str, seconds: float) -> dict[str, float]:
    import rclpy
    from sensor_msgs.msg import JointState

    from atomvla_ros import topics
    from atomvla_ros.latest_reader import LatestReader

    node = rclpy.create_node(f"bench_feedback_{method}")
    latest: dict[str, object] = {}
    handled = [0]
    reader = None
    names = _topics()
    if method == "callbacks":

        def keep(topic: str, m: object) -> None:
            latest[topic] = m
            handled[0] += 1

        for t in names:
            node.create_subscription(JointState, t, lambda m, t=t: keep(t, m), topics.VENDOR_QOS)
    else:
        reader = LatestReader(node)
        for t in names:
            reader.subscribe(t, JointState, t, topics.VENDOR_QOS)
    ticks: list[float] = []
    state = np.zeros(14)

    def cycle() -> None:
        ticks.append(time.monotonic())
        if reader is not None:
            for t in names:
                m = reader.take(t)
                if m is not None:
                    latest[t] = m
                    handled[0] += 1
        for i, t in enumerate(names):  # the 14-D state the cycle works from
            m = latest.get(t)
            if m is not None:
                n = len(m.position)  # type: ignore[attr-defined]
                state[i * 6 : i * 6 + n] = m.position  # type: ignore[attr-defined]

    node.create_timer(0.01, cycle)
    # settle (discovery), then measure
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    ticks.clear()
    handled[0] = 0
    c0, w0 = time.process_time(), time.monotonic()
    end = w0 + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    cpu, wall = time.process_time() - c0, time.monotonic() - w0
    if reader is not None:
        reader.destroy()
    node.destroy_node()
    periods = np.diff(ticks) * 1e3 if len(ticks) > 2 else np.array([np.nan])
    return {
        "cpu": cpu / wall,
        "msgs_per_s": handled[0] / wall,
        "p50": float(np.median(periods)),
        "p99": float(np.quantile(periods, 0.99)),
        "max": float(periods.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one short repeat (smoke run)")
    ap.add_argument("--rate", type=float, default=400.0, help="publish rate of each feedback topic [Hz]")
    ap.add_argument("--seconds", type=float, default=8.0, help="measured window per method and repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.quick:
        a.seconds, a.repeats = 2.0, 1
    if a.publisher:
        return publisher(a.rate, a.seconds)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    total = a.repeats * 2 * (a.seconds + 1.0) + 6.0
    pub = subprocess.Popen(
        [sys.executable, __file__, "--publisher", "--rate", str(a.rate), "--seconds", str(total)],
        stdout=subprocess.DEVNULL,
    )
    rclpy.init()
    try:
        time.sleep(2.0)  # the publisher's start-up
        res: dict[str, list[dict[str, float]]] = {"callbacks": [], "LatestReader": []}
        for _ in range(a.repeats):  # alternate, so a change in machine load hits both
            for method in res:
                res[method].append(consume(method, a.seconds))
    finally:
        rclpy.shutdown()
        pub.send_signal(signal.SIGINT)
        try:
            pub.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pub.kill()
            pub.wait()
    print(
        f"feedback intake: 4 topics x {a.rate:g} Hz published, a 100 Hz cycle reads the newest state; "
        f"median of {a.repeats} x {a.seconds:g} s"
    )
    print(f"{'method':<14} {'CPU (cores)':>11} {'msgs/s':>8} {'period p50':>11} {'p99':>7} {'max':>7}  [ms]")
    med = {m: {k: float(np.median([r[k] for r in rs])) for k in rs[0]} for m, rs in res.items()}
    for m, r in med.items():
        print(f"{m:<14} {r['cpu']:>11.3f} {r['msgs_per_s']:>8.0f} {r['p50']:>11.2f} {r['p99']:>7.2f} {r['max']:>7.2f}")
    ratio = med["LatestReader"]["cpu"] / max(med["callbacks"]["cpu"], 1e-9)
    print(f"CPU ratio LatestReader / callbacks: {ratio:.2f}")


if __name__ == "__main__":
    main()
