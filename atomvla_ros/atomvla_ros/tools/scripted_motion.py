"""A scripted vendor-interface client: moves both arms through demo waypoints, closes and opens
the grippers, and reports what the robot (the MuJoCo shim or a real R1 Lite) did.

    python -m atomvla_ros.tools.scripted_motion [--rate 30] [--timeout 60]

It speaks only the vendor topics (atomvla_ros.topics): arm targets (6 positions, header stamp set,
names empty) and gripper targets (position=[g]) at --rate Hz, like the vendor's own clients;
it listens to joint feedback and the three JPEG camera streams. At the end of each segment it
holds the waypoint until the feedback is within tolerance (at most 3 s more, so a robot slower
than real time still completes). Exit status 1 if a waypoint is missed or a camera sends nothing;
feedback slower than 200 Hz is reported.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import numpy as np
import rclpy
import simplejpeg
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import Bool, String

from atomvla_core.robot import ACTION_DIM, SIDES, arm_slice, gripper_index, load_joint_limits
from atomvla_core.sim.waypoints import WaypointTrajectory, demo_waypoints

from atomvla_ros import topics

ARM_TOL_RAD = 0.02
GRIPPER_TOL = 3.0
MIN_FEEDBACK_HZ = 200.0
SETTLE_TIMEOUT_S = 3.0  # after a segment's planned end, how long to wait for the robot to arrive


class ScriptedMotion(Node):
    def __init__(self) -> None:
        super().__init__("scripted_motion")
        q = topics.VENDOR_QOS
        # listen best effort like the vendor QoS, with a deeper reader queue so that counting the
        # feedback rate measures the robot, not this Python client's wake-ups
        listen = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=100)
        self._lock = threading.Lock()
        self.q = np.full(ACTION_DIM, np.nan)
        self.feedback_times: list[float] = []
        self.frames: dict[str, int] = {c: 0 for c in topics.CAMERA_TOPICS}
        self.frame_size: dict[str, tuple[int, int]] = {}
        self.task_info: dict | None = None
        self.success: bool | None = None
        for s in SIDES:
            self.create_subscription(JointState, topics.feedback_arm(s), lambda m, s=s: self._on_arm(s, m), listen)
            self.create_subscription(
                JointState, topics.feedback_gripper(s), lambda m, s=s: self._on_gripper(s, m), listen
            )
        for c, t in topics.CAMERA_TOPICS.items():
            self.create_subscription(CompressedImage, t, lambda m, c=c: self._on_frame(c, m), q)
        self.create_subscription(String, topics.SIM_TASK_INFO, self._on_info, topics.LATCHED_QOS)
        self.create_subscription(
            Bool, topics.SIM_TASK_SUCCESS, lambda m: setattr(self, "success", bool(m.data)), topics.RELIABLE_QOS
        )
        self.arm_pub = {s: self.create_publisher(JointState, topics.command_arm(s), q) for s in SIDES}
        self.grip_pub = {s: self.create_publisher(JointState, topics.command_gripper(s), q) for s in SIDES}

    def _on_arm(self, side: str, msg: JointState) -> None:
        with self._lock:
            self.q[arm_slice(side)] = msg.position[:6]
            if side == "left":
                self.feedback_times.append(time.monotonic())

    def _on_gripper(self, side: str, msg: JointState) -> None:
        with self._lock:
            self.q[gripper_index(side)] = msg.position[0]

    def _on_frame(self, cam: str, msg: CompressedImage) -> None:
        self.frames[cam] += 1
        if cam not in self.frame_size:
            h, w, _, _ = simplejpeg.decode_jpeg_header(bytes(msg.data))
            self.frame_size[cam] = (w, h)

    def _on_info(self, msg: String) -> None:
        self.task_info = json.loads(msg.data)

    def state(self) -> np.ndarray:
        with self._lock:
            return self.q.copy()

    def command(self, q14: np.ndarray) -> None:
        stamp = self.get_clock().now().to_msg()
        for s in SIDES:
            m = JointState()
            m.header.stamp = stamp
            m.position = [float(x) for x in q14[arm_slice(s)]]
            self.arm_pub[s].publish(m)
            g = JointState()
            g.header.stamp = stamp
            g.position = [float(q14[gripper_index(s)])]
            self.grip_pub[s].publish(g)


def run(rate_hz: float, timeout_s: float) -> int:
    node = ScriptedMotion()
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()

    def spin() -> None:  # stop by flag: shutting an executor down under spin() races in rclpy
        while not stop.is_set() and rclpy.ok():
            ex.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    t_begin = time.monotonic()
    try:
        while not np.all(np.isfinite(node.state())):
            if time.monotonic() - t_begin > min(30.0, timeout_s):
                print("scripted motion: no arm/gripper feedback from the robot within 30 s", file=sys.stderr)
                return 1
            time.sleep(0.05)
        start = node.state()
        traj = WaypointTrajectory(start, demo_waypoints(), load_joint_limits())
        info = node.task_info or {}
        print(
            f"scripted motion: {len(traj.waypoints)} waypoints, {traj.duration:.1f} s, commands at {rate_hz:g} Hz"
            + (
                f'; sim task {info.get("task")} seed {info.get("seed")} ({info.get("perturbation")}): "{info.get("instruction")}"'
                if info
                else ""
            )
        )
        checks = traj.check_times()
        results = []
        t0 = time.monotonic()
        n_fb0 = len(node.feedback_times)
        period = 1.0 / rate_hz
        offset = 0.0  # wall time spent holding a waypoint until the robot got there
        wait_start: float | None = None
        k = 0
        while checks:
            wall = time.monotonic() - t0
            if time.monotonic() - t_begin > timeout_s:
                print(f"scripted motion: timed out after {timeout_s:g} s", file=sys.stderr)
                return 1
            i, t_check = checks[0]
            t_traj = min(wall - offset, t_check) if wait_start is not None else wall - offset
            node.command(traj.target(t_traj))
            if t_traj >= t_check:
                wp = np.asarray(traj.waypoints[i].q)
                err = np.abs(node.state() - wp)
                arm_err = {s: float(err[arm_slice(s)].max()) for s in SIDES}
                grip_err = {s: float(err[gripper_index(s)]) for s in SIDES}
                reached = max(arm_err.values()) < ARM_TOL_RAD and max(grip_err.values()) < GRIPPER_TOL
                wait_start = wall if wait_start is None else wait_start
                if reached or wall - wait_start > SETTLE_TIMEOUT_S:  # a slow robot gets time to arrive
                    results.append((traj.waypoints[i].name, wall, wall - wait_start, arm_err, grip_err, reached))
                    checks.pop(0)
                    offset += wall - wait_start
                    wait_start = None
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
        elapsed = time.monotonic() - t0
        fb_rate = (len(node.feedback_times) - n_fb0) / elapsed
        ok = True
        print(
            f"{'waypoint':<16}{'at [s]':>8}{'waited [s]':>11}{'left arm err':>16}{'right arm err':>16}{'left grip':>11}{'right grip':>12}"
        )
        for name, t, waited, ae, ge, reached in results:
            ok &= reached
            print(
                f"{name:<16}{t:8.2f}{waited:11.2f}{ae['left']:12.2e} rad{ae['right']:12.2e} rad{ge['left']:11.1f}{ge['right']:12.1f}"
                + ("" if reached else "   MISSED")
            )
        print(
            f"feedback: {topics.feedback_arm('left')} at {fb_rate:.0f} Hz (received)"
            + (
                ""
                if fb_rate >= MIN_FEEDBACK_HZ
                else f"  - below {MIN_FEEDBACK_HZ:g} Hz: the machine is busy, or the robot is slow"
            )
        )
        for c, topic in topics.CAMERA_TOPICS.items():
            n = node.frames[c]
            w, h = node.frame_size.get(c, (0, 0))
            print(f"camera {c:<12} {topic}: {n} JPEG frames ({n / elapsed:.1f} Hz), {w}x{h}")
            ok &= n > 0
        if node.success is not None:
            print(f"task success (ground truth /sim/task_success): {node.success} (no pick attempted: expected False)")
        print("scripted motion: OK" if ok else "scripted motion: FAILED (see above)")
        return 0 if ok else 1
    finally:
        stop.set()
        spinner.join(timeout=2.0)
        ex.shutdown()
        node.destroy_node()


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv if argv is None else argv
    args_ros = rclpy.utilities.remove_ros_args(argv)
    ap = argparse.ArgumentParser(
        prog="python -m atomvla_ros.tools.scripted_motion", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--rate", type=float, default=30.0, help="command rate [Hz] (vendor clients: 15-30)")
    ap.add_argument("--timeout", type=float, default=60.0, help="give up after this many seconds")
    a = ap.parse_args(args_ros[1:])
    rclpy.init(args=argv)
    try:
        rc = run(a.rate, a.timeout)
    finally:
        if rclpy.ok():
            rclpy.shutdown()
    raise SystemExit(rc)


if __name__ == "__main__":
    main()
