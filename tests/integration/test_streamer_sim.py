"""streamer_node driving the MuJoCo hardware shim (sim_robot_node), both as processes.

A stream of chunks (10 Hz, 10 steps at 15 Hz, 50 ms latency) moves both arms and grippers to a
target; the shim's joint feedback must track the streamer's commands within TRACK_TOL during
the motion and settle on the target within SETTLE_TOL.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)
import mujoco  # noqa: E402,F401 (required: must fail, not skip)

from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, SIDES, arm_slice, gripper_index  # noqa: E402
from atomvla_ros import topics  # noqa: E402
from atomvla_ros.conversions import chunk_to_msg  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ARM = list(ARM_INDICES)
TRACK_TOL_ARM = 0.02  # rad: shim feedback vs the latest command while moving at ~0.13 rad/s (seen: 0.006)
SETTLE_TOL_ARM = 0.01  # rad: feedback vs target 1.5 s after the motion ended
SETTLE_TOL_GRIPPER = 3.0  # gripper units (0..100)


class Observer:
    """Records the shim's feedback and the streamer's commands; publishes chunks."""

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node("streamer_sim_observer", context=self.ctx)
        self.lock = threading.Lock()
        self.fb = np.full(14, np.nan)
        self.cmd = np.full(14, np.nan)
        self.pairs: list[tuple[float, np.ndarray, np.ndarray]] = []  # (time, feedback, latest command)
        q = topics.VENDOR_QOS
        for s in SIDES:
            self.node.create_subscription(
                JointState, topics.feedback_arm(s), lambda m, s=s: self._fb(arm_slice(s), m.position[:6]), q
            )
            self.node.create_subscription(
                JointState, topics.feedback_gripper(s), lambda m, s=s: self._fb(gripper_index(s), m.position[0]), q
            )
            self.node.create_subscription(
                JointState, topics.command_arm(s), lambda m, s=s: self._cmd(arm_slice(s), m.position), q
            )
            self.node.create_subscription(
                JointState, topics.command_gripper(s), lambda m, s=s: self._cmd(gripper_index(s), m.position[0]), q
            )
        self.pub_chunk = self.node.create_publisher(JointTrajectory, topics.ACTION_CHUNK, topics.RELIABLE_QOS)
        self.exec = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.thread = threading.Thread(target=self.exec.spin, daemon=True)
        self.thread.start()

    def _fb(self, where, value) -> None:
        with self.lock:
            self.fb[where] = value
            if where == gripper_index("right"):
                self.pairs.append((time.monotonic(), self.fb.copy(), self.cmd.copy()))

    def _cmd(self, where, value) -> None:
        with self.lock:
            self.cmd[where] = value

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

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


def test_chunks_drive_the_simulated_arms_to_the_target(start_node, tmp_path):
    obs = Observer()
    cams_off = {f"cameras.{c}.rate_hz": 0.0 for c in topics.CAMERAS}
    sim = start_node("sim_robot_node", feedback_rate_hz=200.0, **cams_off)
    streamer = None
    try:
        assert obs.wait(lambda: np.all(np.isfinite(obs.fb)), 60.0), "no feedback from sim_robot_node"
        streamer = start_node("streamer_node")
        assert obs.wait(lambda: np.all(np.isfinite(obs.cmd)), 30.0), "no commands from streamer_node"
        time.sleep(0.5)
        with obs.lock:
            start = obs.cmd.copy()
        target = start.copy()
        target[ARM] += np.tile([0.2, 0.15, -0.2, 0.2, 0.2, 0.2], 2)
        target[list(GRIPPER_INDICES)] = 30.0
        t0, T = obs.now() + 0.1, 1.5

        def ref(t: float) -> np.ndarray:
            return start + np.clip((t - t0) / T, 0.0, 1.0) * (target - start)

        n0 = len(obs.pairs)
        end = time.monotonic() + T + 1.7
        while time.monotonic() < end:
            stamp = obs.now() - 0.05
            obs.pub_chunk.publish(chunk_to_msg(np.array([ref(stamp + i / 15) for i in range(10)]), stamp, 1 / 15))
            time.sleep(0.1)
        with obs.lock:
            pairs = obs.pairs[n0:]
            final = obs.fb.copy()
        moving = [(fb, cmd) for _, fb, cmd in pairs if np.all(np.isfinite(cmd))]
        track = max(np.max(np.abs(fb - cmd)[ARM]) for fb, cmd in moving)
        settle = np.abs(final - target)
        print(
            f"shim feedback vs command while moving: max {track:.4f} rad (arm); "
            f"final error arm {settle[ARM].max():.4f} rad, grippers {settle[list(GRIPPER_INDICES)].max():.2f}"
        )
        assert track < TRACK_TOL_ARM
        assert settle[ARM].max() < SETTLE_TOL_ARM
        assert settle[list(GRIPPER_INDICES)].max() < SETTLE_TOL_GRIPPER
        assert sim.poll() is None and streamer.poll() is None
    finally:  # start_node stops both processes
        obs.close()
        for name in ("sim_robot_node", "streamer_node"):
            p = tmp_path / f"{name}.log"
            if p.exists():
                print(f"--- {name}.log\n" + p.read_text()[-2000:])
