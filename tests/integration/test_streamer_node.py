"""streamer_node as a process, driven over real rclpy by a fake robot that echoes its commands.

The fake robot (in this test process) publishes the vendor feedback topics from its state and
sets its state to every command it receives: a perfect position-controlled arm. What it checks:
nothing is published before feedback, nothing moves before a chunk, a stream of chunks drives
the arms to the target within the limits, a bad chunk is counted and ignored, the watchdog
holds when chunks stop, the e-stop latches (False does not release it) and the reset service
releases it; /diagnostics reports all of it.
"""

from __future__ import annotations

import bisect
import os
import threading
import time

import numpy as np
import pytest

import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from atomvla_core.robot import (
    ARM_INDICES,
    LEFT_GRIPPER,
    RIGHT_GRIPPER,
    SIDES,
    arm_slice,
    gripper_index,
    home_position,
    load_joint_limits,
)  # noqa: E402
from atomvla_ros import topics  # noqa: E402
from atomvla_ros.conversions import chunk_to_msg, stamp_to_sec  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]
LIM = load_joint_limits()
RATE = 100.0
RESET = "/atomvla/streamer/reset_estop"


class Robot:
    """Test-side node: feedback publisher (echo of the commands), chunk/e-stop client, diagnostics."""

    def __init__(self, q0: np.ndarray, echo: bool = True) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fake_robot", context=self.ctx)
        self.lock = threading.Lock()
        self.q = q0.copy()
        self.echo = echo
        self.feedback_on = False
        self.commands: list[tuple[float, float, np.ndarray]] = []  # (receive time, stamp, 14-D)
        self._parts: dict[float, dict[tuple[int, int], list[float]]] = {}  # one cycle's 4 messages, by stamp
        self.diag: dict[str, str] = {}
        self.diag_level = None
        q = topics.VENDOR_QOS
        self.pub_arm = {s: self.node.create_publisher(JointState, topics.feedback_arm(s), q) for s in SIDES}
        self.pub_grip = {s: self.node.create_publisher(JointState, topics.feedback_gripper(s), q) for s in SIDES}
        for s in SIDES:
            self.node.create_subscription(
                JointState, topics.command_arm(s), lambda m, s=s: self._on_cmd(arm_slice(s), m), q
            )
            self.node.create_subscription(
                JointState, topics.command_gripper(s), lambda m, s=s: self._on_cmd(gripper_index(s), m), q
            )
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.DIAGNOSTICS_QOS)
        self.pub_chunk = self.node.create_publisher(JointTrajectory, topics.ACTION_CHUNK, topics.RELIABLE_QOS)
        self.pub_estop = self.node.create_publisher(Bool, topics.ESTOP, topics.ESTOP_QOS)
        self.reset = self.node.create_client(Trigger, RESET)
        self.node.create_timer(1 / 200.0, self._publish_feedback)
        self.exec = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.thread = threading.Thread(target=self.exec.spin, daemon=True)
        self.thread.start()

    def _on_cmd(self, where, msg: JointState) -> None:
        # A cycle is 4 messages on 4 topics with one stamp; DDS does not order delivery across
        # topics, so they are joined by stamp (under load a cycle's right gripper can arrive before
        # its left arm) and kept in stamp order.
        with self.lock:
            if isinstance(where, slice):
                assert len(msg.position) == 6 and list(msg.name) == []
                key = (where.start, where.stop)
            else:
                assert len(msg.position) == 1
                key = (where, where + 1)
            stamp = stamp_to_sec(msg.header.stamp)
            parts = self._parts.setdefault(stamp, {})
            parts[key] = list(msg.position)
            if len(parts) == 4:
                del self._parts[stamp]
                cmd = np.full(14, np.nan)
                for (a, b), v in parts.items():
                    cmd[a:b] = v
                bisect.insort(self.commands, (time.monotonic(), stamp, cmd), key=lambda c: c[1])
                if self.echo and np.all(np.isfinite(cmd)):
                    self.q = cmd

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("streamer_node"):
                with self.lock:
                    self.diag = {kv.key: kv.value for kv in st.values}
                    self.diag_level = st.level[0] if isinstance(st.level, bytes) else int(st.level)

    def _publish_feedback(self) -> None:
        if not self.feedback_on:
            return
        with self.lock:
            q = self.q.copy()
        for s in SIDES:
            m = JointState(name=[f"{s}_arm_joint{i}" for i in range(1, 7)], position=q[arm_slice(s)].tolist())
            m.header.stamp = self.node.get_clock().now().to_msg()
            self.pub_arm[s].publish(m)
            g = JointState(name=[f"{s}_gripper"], position=[float(q[gripper_index(s)])])
            self.pub_grip[s].publish(g)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def wait(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if cond():
                    return True
            time.sleep(0.02)
        with self.lock:
            return cond()

    def call_reset(self) -> Trigger.Response:
        assert self.reset.wait_for_service(timeout_sec=5.0)
        fut = self.reset.call_async(Trigger.Request())
        end = time.monotonic() + 5.0
        while not fut.done() and time.monotonic() < end:
            time.sleep(0.01)
        assert fut.done(), "reset service did not answer"
        return fut.result()

    def close(self) -> None:
        self.exec.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=5)


TRACK_TOL = 0.02  # rad: starting from rest onto the 0.15 rad/s reference lags ~0.008-0.01 rad


def reference(q_from: np.ndarray, q_to: np.ndarray, t0: float, T: float, t: float) -> np.ndarray:
    return q_from + np.clip((t - t0) / T, 0.0, 1.0) * (q_to - q_from)


def ramp_chunk(
    q_from: np.ndarray, q_to: np.ndarray, t0: float, T: float, stamp: float, n: int = 10, dt: float = 1 / 15
):
    """A chunk of the reference that goes from q_from (at t0) to q_to (at t0 + T) in a straight line."""
    rows = [reference(q_from, q_to, t0, T, stamp + i * dt) for i in range(n)]
    return chunk_to_msg(np.array(rows), stamp, dt)


def assert_steps_within_limits(commands, rel_tol: float = 1e-6) -> None:
    """Each published command moves at most max_velocity x the time since the previous one (the
    streamer advances by the stamp-to-stamp time, at least half a period: ChunkStreamer.step)."""
    stamps = np.array([c[1] for c in commands])
    q = np.array([c[2] for c in commands])
    # cycles between messages, not rounded: a timer firing 1.4 periods late moves 1.4 periods' worth
    gaps = np.maximum(np.diff(stamps) * RATE, 0.5)[:, None]
    step = np.abs(np.diff(q, axis=0))
    assert np.all(step <= LIM.max_velocity / RATE * gaps * (1 + rel_tol) + 1e-9)


def test_streamer_node_follows_chunks_holds_and_latches_estop(tmp_path, start_node):
    q0 = home_position()
    q0[ARM_INDICES[0]] = 0.05
    robot = Robot(q0)
    cpu = min(os.sched_getaffinity(0))
    proc = start_node("streamer_node", control_rate_hz=RATE, chunk_timeout=0.3, cpu_affinity=cpu)
    try:
        # 1. No feedback yet: the node publishes nothing and says why.
        assert robot.wait(lambda: robot.diag.get("state") == "waiting_for_feedback", 20.0), (
            "no diagnostics from streamer_node"
        )
        # pinned as asked (realtime_priority stays 0 here: never SCHED_FIFO on a shared test machine)
        assert robot.diag.get("scheduling") == f"SCHED_OTHER 0 on CPUs [{cpu}]", robot.diag
        assert robot.diag.get("clock") == "wall"
        time.sleep(0.3)
        assert robot.commands == []
        # 2. Feedback: it holds the measured pose exactly, and does not move without a chunk.
        robot.feedback_on = True
        assert robot.wait(lambda: len(robot.commands) > 50, 5.0)
        with robot.lock:
            held = np.array([c[2] for c in robot.commands])
        np.testing.assert_array_equal(held, np.tile(q0, (len(held), 1)))
        assert robot.wait(lambda: robot.diag.get("state") == "holding", 3.0)

        # 3. A stream of chunks (10 Hz, 10 steps at 15 Hz, 50 ms inference latency) to a target.
        target = q0.copy()
        target[list(ARM_INDICES)] += 0.15
        target[LEFT_GRIPPER] -= 40.0
        target[RIGHT_GRIPPER] -= 70.0
        t0, T = robot.now(), 1.0
        n_before = len(robot.commands)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            robot.pub_chunk.publish(ramp_chunk(q0, target, t0, T, robot.now() - 0.05))
            time.sleep(0.1)
        with robot.lock:
            moving = list(robot.commands[n_before:])
            assert robot.diag.get("state") == "following", robot.diag
        np.testing.assert_allclose(moving[-1][2], target, atol=1e-4)
        assert_steps_within_limits(moving)
        # ... and it followed the time-indexed reference all the way, not just reached the end.
        arm = list(ARM_INDICES)
        err = [np.max(np.abs(c[2] - reference(q0, target, t0, T, c[1]))[arm]) for c in moving]
        print(f"tracking error vs the chunk reference: max {max(err):.4f} rad, final {err[-1]:.2e}")
        assert max(err) < TRACK_TOL

        # 4. A NaN chunk is counted and ignored; motion continues on the last good plan.
        bad = ramp_chunk(target, target, t0, T, robot.now())
        bad.points[3].positions[2] = float("nan")
        robot.pub_chunk.publish(bad)
        assert robot.wait(lambda: robot.diag.get("rejected.non_finite") == "1", 3.0), robot.diag

        # 5. Chunks stopped: the watchdog holds.
        assert robot.wait(lambda: robot.diag.get("state") == "stopped_by_watchdog", 3.0), robot.diag
        assert robot.diag_level == 1  # WARN

        # 6. E-stop while following a new motion: latched, held; False does not release it.
        back_t0 = robot.now()
        for _ in range(3):
            robot.pub_chunk.publish(ramp_chunk(target, q0, back_t0, 1.0, robot.now() - 0.02))
            time.sleep(0.1)
        robot.pub_estop.publish(Bool(data=True))
        assert robot.wait(lambda: robot.diag.get("state") == "estopped", 3.0), robot.diag
        assert robot.diag_level == 2  # ERROR
        time.sleep(0.6)  # fully stopped by now
        robot.pub_estop.publish(Bool(data=False))
        robot.pub_chunk.publish(ramp_chunk(target, q0, back_t0, 1.0, robot.now()))
        n_latched = len(robot.commands)
        time.sleep(0.5)
        with robot.lock:
            latched = np.array([c[2] for c in robot.commands[n_latched:]])
            assert robot.diag.get("state") == "estopped"
        assert len(latched) > 30
        assert np.all(latched == latched[0]), "commands must be held while the e-stop is latched"
        assert robot.wait(lambda: int(robot.diag.get("rejected.latched", 0)) >= 1, 2.0), robot.diag

        # 7. Reset releases it; the node holds until the next chunk.
        res = robot.call_reset()
        assert res.success, res.message
        assert robot.wait(lambda: robot.diag.get("state") == "holding", 3.0), robot.diag
        with robot.lock:
            d = dict(robot.diag)
            all_cmds = list(robot.commands)
        assert_steps_within_limits(all_cmds)
        assert float(d["period_mean_ms"]) == pytest.approx(1000 / RATE, rel=0.2)
        assert float(d["compute_p99_us"]) > 0
        assert int(d["accepted"]) >= 20 and int(d["estops"]) == 1
        assert proc.poll() is None, "the node must survive all of the above"
    finally:  # start_node stops the node
        robot.close()
        print((tmp_path / "streamer_node.log").read_text()[-3000:])
