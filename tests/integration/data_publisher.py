"""A stand-in for the robot's vendor publishers, for recorder tests and benchmarks/data.py.

    python tests/integration/data_publisher.py --duration 10 --camera-hz 30 --width 1280 --height 720 \
        --joint-hz 500 --counts counts.json

Publishes pre-encoded JPEG CompressedImages on the three camera topics, JointState feedback for
both arms and grippers and commands for both arms and grippers, all with the vendor QoS, as
serialized CDR (atomvla_core.data.cdr, no per-message Python message objects). At exit (end of
--duration, SIGINT or SIGTERM) it writes the published count per topic to --counts.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import simplejpeg
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import String

from atomvla_core.data import cdr
from atomvla_core.data.synthetic import frame_image, joint_trajectory
from atomvla_ros import topics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--camera-hz", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--joint-hz", type=float, default=500.0)
    ap.add_argument("--command-hz", type=float, default=30.0)
    ap.add_argument("--instruction", default="put the red cube into the bowl")
    ap.add_argument("--counts", type=Path, default=None)
    ap.add_argument(
        "--wait-subscribers", type=float, default=10.0, help="wait up to this long for a subscriber on every topic"
    )
    args = ap.parse_args(argv)

    rclpy.init()
    node = Node("data_test_publisher")
    q = topics.VENDOR_QOS
    cams = {c: node.create_publisher(CompressedImage, t, q) for c, t in topics.CAMERA_TOPICS.items()}
    fb = {}
    for s in topics.SIDES:
        fb[topics.feedback_arm(s)] = node.create_publisher(JointState, topics.feedback_arm(s), q)
        fb[topics.feedback_gripper(s)] = node.create_publisher(JointState, topics.feedback_gripper(s), q)
    cmd = {}
    for s in topics.SIDES:
        cmd[topics.command_arm(s)] = node.create_publisher(JointState, topics.command_arm(s), q)
        cmd[topics.command_gripper(s)] = node.create_publisher(JointState, topics.command_gripper(s), q)
    instr = node.create_publisher(String, topics.INSTRUCTION, topics.LATCHED_QOS)
    counts = {t: 0 for t in [*topics.CAMERA_TOPICS.values(), *fb, *cmd, topics.INSTRUCTION]}

    # A few textured JPEGs whose size is typical of a camera frame (~160 kB at 1280x720, q85).
    rng = np.random.default_rng(0)
    jpegs = []
    for i in range(4):
        img = frame_image(i, args.width, args.height)
        noise = rng.integers(0, 20, size=(args.height // 4 + 1, args.width // 4 + 1, 3), dtype=np.uint8)
        tex = np.kron(noise, np.ones((4, 4, 1), dtype=np.uint8))[: args.height, : args.width]
        img = np.clip(img.astype(np.int16) + tex, 0, 255).astype(np.uint8)
        jpegs.append(simplejpeg.encode_jpeg(img, quality=85))

    stop = {"flag": False}

    def _stop(*_):
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)

    deadline = time.monotonic() + args.wait_subscribers
    pubs = [*cams.values(), *fb.values(), *cmd.values()]
    while time.monotonic() < deadline and not all(p.get_subscription_count() > 0 for p in pubs):
        time.sleep(0.05)
    instr.publish(String(data=args.instruction))
    counts[topics.INSTRUCTION] += 1

    t0 = time.monotonic()
    next_cam = next_joint = next_cmd = t0
    k_cam = 0
    while not stop["flag"]:
        now = time.monotonic()
        if now - t0 >= args.duration:
            break
        stamp = time.time_ns()
        if now >= next_joint:
            q14 = joint_trajectory(np.array([now - t0]))[0]
            for s, arm, g in (("left", slice(0, 6), 6), ("right", slice(7, 13), 13)):
                fb[topics.feedback_arm(s)].publish(cdr.encode_joint_state(stamp, q14[arm]))
                fb[topics.feedback_gripper(s)].publish(cdr.encode_joint_state(stamp, q14[g : g + 1]))
                counts[topics.feedback_arm(s)] += 1
                counts[topics.feedback_gripper(s)] += 1
            next_joint += 1.0 / args.joint_hz
            if now - next_joint > 0.1:  # fell far behind: do not burst
                next_joint = now
        if now >= next_cmd:
            q14 = joint_trajectory(np.array([now - t0 + 0.1]))[0]
            for s, arm, g in (("left", slice(0, 6), 6), ("right", slice(7, 13), 13)):
                cmd[topics.command_arm(s)].publish(cdr.encode_joint_state(stamp, q14[arm]))
                cmd[topics.command_gripper(s)].publish(cdr.encode_joint_state(stamp, q14[g : g + 1]))
                counts[topics.command_arm(s)] += 1
                counts[topics.command_gripper(s)] += 1
            next_cmd += 1.0 / args.command_hz
        if now >= next_cam:
            for c, pub in cams.items():
                pub.publish(cdr.encode_compressed_image(stamp, jpegs[k_cam % len(jpegs)], frame_id=c))
                counts[topics.CAMERA_TOPICS[c]] += 1
            k_cam += 1
            next_cam += 1.0 / args.camera_hz
        sleep = min(next_joint, next_cmd, next_cam) - time.monotonic()
        if sleep > 0:
            time.sleep(sleep)
    elapsed = time.monotonic() - t0
    if args.counts:
        args.counts.write_text(
            json.dumps({"elapsed_s": elapsed, "counts": counts, "jpeg_bytes": [len(j) for j in jpegs]})
        )
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
