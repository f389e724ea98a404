"""Bring-up on the robot, tried against the MuJoCo shim standing in for it: the preflight passes on
a healthy robot and names what is missing otherwise; in shadow mode the streamer's commands go to
/atomvla/shadow/... and nothing reaches the vendor command topics, so the robot does not move."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from atomvla_core.robot import SIDES, arm_slice  # noqa: E402
from atomvla_core.runtime.preflight import PreflightConfig  # noqa: E402
from atomvla_ros import topics  # noqa: E402
from atomvla_ros.conversions import chunk_to_msg  # noqa: E402
from atomvla_ros.tools.preflight import run_preflight  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# rates and clock offsets are not what these tests check (tests/unit/test_runtime_preflight.py does):
# thresholds loose enough for a loaded 2-core test machine, where messages arrive >100 ms late
FAST = dataclasses.replace(
    PreflightConfig(), window_s=1.5, min_feedback_hz=20.0, min_camera_hz=1.0, max_clock_offset_s=2.0
)


class Operator:
    """The operator's side: an e-stop publisher, and eyes on the vendor and shadow command topics."""

    def __init__(self, estop: bool = True) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node("robot_bringup_operator", context=self.ctx)
        self.lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.fb = np.full(14, np.nan)
        self.shadow_cmd = np.full(14, np.nan)
        if estop:
            self.estop = self.node.create_publisher(Bool, topics.ESTOP, topics.RELIABLE_QOS)
        deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=100)
        for s in SIDES:
            for t in (topics.command_arm(s), topics.command_gripper(s)):
                for name in (t, topics.shadow(t)):
                    self.node.create_subscription(JointState, name, lambda m, n=name: self._count(n, m), deep)
            self.node.create_subscription(
                JointState, topics.feedback_arm(s), lambda m, s=s: self._fb(s, m), topics.VENDOR_QOS
            )
        self.pub_chunk = self.node.create_publisher(JointTrajectory, topics.ACTION_CHUNK, topics.RELIABLE_QOS)
        self.exec = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.thread = threading.Thread(target=self.exec.spin, daemon=True)
        self.thread.start()

    def _count(self, name: str, msg: JointState) -> None:
        with self.lock:
            self.counts[name] = self.counts.get(name, 0) + 1
            if name == topics.shadow(topics.command_arm("right")):
                self.shadow_cmd[arm_slice("right")] = msg.position[:6]

    def _fb(self, side: str, msg: JointState) -> None:
        with self.lock:
            self.fb[arm_slice(side)] = msg.position[:6]

    def wait(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if cond():
                    return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        self.exec.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=5)


@pytest.fixture
def robot(start_node):
    """The shim as the robot: feedback at 250 Hz, head and left wrist cameras at 10 Hz, right wrist off."""
    cams = {"cameras.head.rate_hz": 10.0, "cameras.wrist_left.rate_hz": 10.0, "cameras.wrist_right.rate_hz": 0.0}
    small = {f"cameras.{c}.{k}": v for c in topics.CAMERAS for k, v in (("width", 160), ("height", 96))}
    return start_node("sim_robot_node", feedback_rate_hz=250.0, **cams, **small)


def test_preflight_passes_against_the_shim_and_names_what_is_missing(robot):
    op = Operator()
    try:
        report = None
        for _ in range(20):  # the shim takes a few seconds to come up: wait for its feedback, then judge
            report = run_preflight(["head", "wrist_left"], FAST)
            if report.ok:
                break
        assert report is not None and report.ok, "\n".join(report.lines())
        # the case was exercised: the feedback really arrived at its rate, and the cameras decoded
        head = next(c for c in report.checks if c.name == "camera head")
        assert head.detail == "decodes, 160x96"
        # a camera the robot does not deliver (the right wrist is switched off)
        report = run_preflight(["head", "wrist_right"], FAST)
        failed = {c.name: c for c in report.failures}
        assert set(failed) == {f"topic {topics.CAMERA_TOPICS['wrist_right']}", "camera wrist_right"}, report.lines()
        assert "no frame received" in failed["camera wrist_right"].detail
        assert report.lines()[-1] == "preflight FAILED (2 check(s))"
    finally:
        op.close()


def test_preflight_without_the_robot_or_an_estop_fails_and_says_why():
    op = Operator(estop=False)
    try:
        report = run_preflight(["head"], dataclasses.replace(FAST, window_s=0.5))
    finally:
        op.close()
    failed = {c.name: c for c in report.failures}
    assert f"topic {topics.feedback_arm('left')}" in failed and "not advertised" in report.lines()[0]
    assert "e-stop" in failed and "joint feedback" in failed and "camera head" in failed


def test_run_robot_preflight_only_cli_exit_codes(robot):
    env = dict(os.environ)
    cmd = [
        sys.executable,
        "-P",
        "-m",
        "atomvla_core.cli",
        "run",
        "robot",
        "--instruction",
        "put the red cube into the bowl",
    ]
    cmd += ["--preflight-only", "--window", "1.5", "--no-estop-check"]
    for _ in range(10):
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
        if p.returncode == 0:
            break
    assert p.returncode == 0 and "preflight passed" in p.stdout, p.stdout + p.stderr
    p = subprocess.run(cmd[:-1], capture_output=True, text=True, env=env, timeout=120)  # the e-stop is required now
    assert p.returncode == 1 and "[FAIL] e-stop" in p.stdout, p.stdout + p.stderr


def test_shadow_mode_publishes_nothing_on_the_vendor_command_topics(robot, start_node):
    op = Operator()
    try:
        arms = [*range(6), *range(7, 13)]  # only the arms' feedback is watched
        assert op.wait(lambda: np.all(np.isfinite(op.fb[arms])), 60.0), "no feedback from the shim"
        start_node("streamer_node", shadow=True)
        shadow_arm = topics.shadow(topics.command_arm("right"))
        assert op.wait(lambda: op.counts.get(shadow_arm, 0) > 20, 30.0), f"no shadow commands: {op.counts}"
        with op.lock:
            home = op.fb.copy()
        home[[6, 13]] = 100.0  # grippers open (only the arms' feedback is watched here)
        # chunks that would move the right arm 0.2 rad per joint over 1.5 s
        t0 = op.node.get_clock().now().nanoseconds * 1e-9
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            stamp = op.node.get_clock().now().nanoseconds * 1e-9 - 0.05
            alpha = np.clip((stamp + np.arange(10) / 15 - t0) / 1.5, 0.0, 1.0)
            chunk = np.tile(home, (10, 1))
            chunk[:, arm_slice("right")] += 0.2 * alpha[:, None]
            op.pub_chunk.publish(chunk_to_msg(chunk, stamp, 1 / 15))
            time.sleep(0.1)
        with op.lock:
            counts, fb, shadow_cmd = dict(op.counts), op.fb.copy(), op.shadow_cmd.copy()
        vendor = {t: counts.get(t, 0) for s in SIDES for t in (topics.command_arm(s), topics.command_gripper(s))}
        assert sum(vendor.values()) == 0, f"commands reached the robot in shadow mode: {vendor}"
        assert op.node.count_publishers(topics.command_arm("right")) == 0
        moved = np.abs(shadow_cmd[arm_slice("right")] - home[arm_slice("right")]).max()
        assert moved > 0.05, f"the shadow commands did not follow the chunks (moved {moved:.3f} rad)"
        still = np.abs(fb[arm_slice("right")] - home[arm_slice("right")]).max()
        assert still < 0.01, f"the robot moved {still:.3f} rad in shadow mode"
    finally:
        op.close()
