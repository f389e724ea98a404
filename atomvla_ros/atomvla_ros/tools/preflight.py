"""Preflight against the live ROS graph: listen to the robot for a window, then judge.

    python -m atomvla_ros.tools.preflight [--cameras head,wrist_left,wrist_right] [--window 3] [--no-estop]

Gathers what atomvla_core.runtime.preflight checks (topic types from the graph, message counts,
header-stamp offsets, the latest joint readings, one decoded JPEG per camera, publishers on the
e-stop topic) and prints the report; exit code 0 when every check passed, 1 otherwise.
`atomvla run robot` runs the same before it starts anything.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from atomvla_core.runtime.preflight import (
    ESTOP_TOPIC,
    PreflightConfig,
    PreflightObservation,
    PreflightReport,
    TopicObservation,
    check_preflight,
    expected_topics,
    feedback_vector,
)

from atomvla_ros import topics


def gather(cameras: list[str], config: PreflightConfig) -> PreflightObservation:
    """Listen for config.window_s on a fresh rclpy context (the caller's, if any, is left alone)."""
    import rclpy
    import simplejpeg
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CompressedImage, JointState

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("atomvla_preflight", context=ctx)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    counts: dict[str, int] = {}
    offsets: dict[str, list[float]] = {}
    arm: dict[str, list[float]] = {}
    grip: dict[str, list[float]] = {}
    last_jpeg: dict[str, bytes] = {}
    # best effort like the vendor QoS, with a deep reader queue so counts measure the robot, not us
    deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=200)

    def on_msg(topic: str, msg, kind: str, key: str) -> None:
        counts[topic] = counts.get(topic, 0) + 1
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if kind != "camera" and stamp > 0:
            offsets.setdefault(topic, []).append(time.time() - stamp)
        if kind == "arm":
            arm[key] = list(msg.position)
        elif kind == "gripper":
            grip[key] = list(msg.position)
        else:
            last_jpeg[key] = bytes(msg.data)

    def callback(topic: str, kind: str, key: str) -> Callable[[Any], None]:
        return lambda m: on_msg(topic, m, kind, key)

    try:
        for side in topics.SIDES:
            for kind, topic in (("arm", topics.feedback_arm(side)), ("gripper", topics.feedback_gripper(side))):
                node.create_subscription(JointState, topic, callback(topic, kind, side), deep)
        for cam in cameras:
            topic = topics.CAMERA_TOPICS[cam]
            node.create_subscription(CompressedImage, topic, callback(topic, "camera", cam), deep)
        # discovery first (not counted): until every expected topic shows a publisher, at most
        # config.discovery_s, and never less than a moment for the subscriptions to match
        expected = expected_topics(cameras)
        t_start = time.monotonic()
        while time.monotonic() < t_start + config.discovery_s:
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() > t_start + 0.2 and all(node.count_publishers(t) > 0 for t in expected):
                break
        t_end = time.monotonic() + 0.2
        while time.monotonic() < t_end:
            executor.spin_once(timeout_sec=0.01)
        counts.clear()
        offsets.clear()
        t0 = time.monotonic()
        while time.monotonic() < t0 + config.window_s:
            executor.spin_once(timeout_sec=0.01)
        window = time.monotonic() - t0
        obs = PreflightObservation(window_s=window)
        for topic in expected:
            # what publishers offer (a topic someone only subscribes to is not there)
            offered = sorted({i.topic_type for i in node.get_publishers_info_by_topic(topic)})
            obs.topics[topic] = TopicObservation(
                types=tuple(offered),
                count=counts.get(topic, 0),
                stamp_offsets_s=tuple(offsets.get(topic, ())),
            )
        obs.joint_feedback = feedback_vector(arm, grip)
        for cam in cameras:
            data = last_jpeg.get(cam)
            if data is None:
                obs.camera_decode[cam] = "no frame received"
                continue
            try:
                img = simplejpeg.decode_jpeg(data)
                obs.camera_decode[cam] = f"{img.shape[1]}x{img.shape[0]}"
            except ValueError as e:
                obs.camera_decode[cam] = f"does not decode as JPEG ({e})"
        obs.estop_publishers = node.count_publishers(ESTOP_TOPIC)
        return obs
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def run_preflight(cameras: list[str], config: PreflightConfig | None = None) -> PreflightReport:
    config = config or PreflightConfig()
    return check_preflight(gather(cameras, config), cameras, config)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cameras", default="head,wrist_left,wrist_right", help="comma-separated cameras to check")
    ap.add_argument("--window", type=float, default=PreflightConfig.window_s, help="seconds to listen")
    ap.add_argument(
        "--discovery",
        type=float,
        default=PreflightConfig.discovery_s,
        help="at most this many seconds for every expected topic to be discovered before listening",
    )
    ap.add_argument("--no-estop", action="store_true", help="do not require an e-stop publisher")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    cams = [c for c in a.cameras.split(",") if c]
    cfg = replace(PreflightConfig(), window_s=a.window, discovery_s=a.discovery, require_estop=not a.no_estop)
    report = run_preflight(cams, cfg)
    print("\n".join(report.lines()))
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
