"""The hardware shim as a process: `python -m atomvla_ros.sim_robot_node`, spoken to over real
rclpy on loopback in this run's own ROS_DOMAIN_ID (tests/conftest.py)."""

from __future__ import annotations

import collections
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)
import simplejpeg  # noqa: E402 (a required package: failing to import must fail the suite)

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CompressedImage, JointState  # noqa: E402
from std_msgs.msg import Bool, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from atomvla_core.robot import home_position  # noqa: E402
from atomvla_ros import topics  # noqa: E402
from atomvla_ros.conversions import stamp_to_sec  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SIZES = {"head": (320, 180), "wrist_left": (160, 120), "wrist_right": (200, 112)}


def _node_cmd() -> list[str]:
    args = [
        sys.executable,
        "-P",
        "-m",
        "atomvla_ros.sim_robot_node",
        "--ros-args",
        "-p",
        "seed:=3",
        "-p",
        "feedback_rate_hz:=250",
    ]
    for cam, (w, h) in SIZES.items():
        args += [
            "-p",
            f"cameras.{cam}.width:={w}",
            "-p",
            f"cameras.{cam}.height:={h}",
            "-p",
            f"cameras.{cam}.rate_hz:=10",
        ]
    return args


class Probe:
    """A client node that records everything the shim publishes."""

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node("sim_shim_probe", context=self.ctx)
        self.exec = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.last: dict[str, object] = {}
        self.right_arm: collections.deque = collections.deque(maxlen=2000)  # (stamp, position)
        self.count: dict[str, int] = {}
        q = topics.VENDOR_QOS
        # feedback: best effort like the vendor QoS but a deeper reader queue, so the counts measure
        # the shim rather than how often this Python probe gets scheduled on a busy machine
        deep = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=100)
        for s in ("left", "right"):
            self._sub(JointState, topics.feedback_arm(s), f"arm_{s}", deep)
            self._sub(JointState, topics.feedback_gripper(s), f"gripper_{s}", deep)
        self._sub(JointState, topics.FEEDBACK_TORSO, "torso", q)
        for cam, topic in topics.CAMERA_TOPICS.items():
            self._sub(CompressedImage, topic, cam, q)
        self._sub(DiagnosticArray, topics.DIAGNOSTICS, "diag", topics.DIAGNOSTICS_QOS)
        self._sub(String, topics.SIM_TASK_INFO, "info", topics.LATCHED_QOS)
        self._sub(Bool, topics.SIM_TASK_SUCCESS, "success", topics.RELIABLE_QOS)
        self._sub(PoseArray, topics.SIM_OBJECT_POSES, "poses", topics.RELIABLE_QOS)
        self.arm_cmd = {s: self.node.create_publisher(JointState, topics.command_arm(s), q) for s in ("left", "right")}
        self.grip_cmd = {
            s: self.node.create_publisher(JointState, topics.command_gripper(s), q) for s in ("left", "right")
        }
        self.reset = self.node.create_client(Trigger, "/sim/reset")

    def _sub(self, typ, topic, key, qos) -> None:
        def cb(msg, key=key):
            self.last[key] = msg
            self.count[key] = self.count.get(key, 0) + 1
            if key == "arm_right":
                self.right_arm.append((stamp_to_sec(msg.header.stamp), np.asarray(msg.position[:6])))

        self.node.create_subscription(typ, topic, cb, qos)

    def spin_until(self, pred, timeout: float, publish=None) -> bool:
        end = time.monotonic() + timeout
        next_pub = 0.0
        while time.monotonic() < end:
            if publish is not None and time.monotonic() >= next_pub:
                publish()  # best-effort topics: repeat a command like a real client does
                next_pub = time.monotonic() + 0.05
            self.exec.spin_once(timeout_sec=0.01)
            if pred():
                return True
        return False

    def send_arm(self, side: str, q) -> None:
        m = JointState()
        m.header.stamp = self.node.get_clock().now().to_msg()
        m.position = [float(x) for x in q]
        self.arm_cmd[side].publish(m)

    def send_gripper(self, side: str, g) -> None:
        m = JointState()
        m.position = [float(x) for x in g]
        self.grip_cmd[side].publish(m)

    def diag_values(self) -> dict[str, str]:
        msg = self.last.get("diag")
        return {kv.key: kv.value for st in msg.status for kv in st.values} if msg else {}

    def close(self) -> None:
        self.exec.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    log = Path(tmp_path_factory.mktemp("shim")) / "node.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            _node_cmd(), stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ), cwd=str(log.parent)
        )
    probe = Probe()
    try:
        yield proc, probe, log
    finally:
        probe.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _arm(probe: Probe, side: str) -> np.ndarray:
    return np.asarray(probe.last[f"arm_{side}"].position[:6])


def _wait_for_feedback(probe: Probe, log: Path) -> None:
    """Each test may run alone (pytest -k): wait for the shim's feedback rather than assume an
    earlier test did."""
    keys = ("arm_left", "arm_right", "gripper_left", "gripper_right")
    assert probe.spin_until(lambda: all(k in probe.last for k in keys), 30.0), (
        f"no feedback from the shim; log:\n{log.read_text()}"
    )


RIGHT_TARGET = np.array([0.4, 1.0, -1.1, 0.3, -0.2, 0.5])
RIGHT_GRIPPER = 40.0


def _drive_right_arm(probe: Probe) -> bool:
    """Command the right arm and gripper to RIGHT_TARGET / RIGHT_GRIPPER until they get there."""
    return probe.spin_until(
        lambda: (
            np.abs(_arm(probe, "right") - RIGHT_TARGET).max() < 0.01
            and abs(probe.last["gripper_right"].position[0] - RIGHT_GRIPPER) < 1.5
        ),
        10.0,
        publish=lambda: (probe.send_arm("right", RIGHT_TARGET), probe.send_gripper("right", [RIGHT_GRIPPER])),
    )


@pytest.mark.realtime
# one rerun: a live 100 Hz rate; on 2026-12-25 it failed once alone in the realtime phase while the
# shared host stalled (bag play's pacing test saw a 167 ms stall the same half hour); a shim that
# cannot keep the rate fails both tries
@pytest.mark.flaky(reruns=1)
def test_feedback_and_task_info_arrive(shim):
    proc, probe, log = shim
    ok = probe.spin_until(
        lambda: all(
            k in probe.last for k in ("arm_left", "arm_right", "gripper_left", "gripper_right", "torso", "info")
        ),
        30.0,
    )
    assert ok, f"no feedback from the shim; log:\n{log.read_text()}"
    assert proc.poll() is None
    info = json.loads(probe.last["info"].data)
    assert (
        info["task"] == "cube_to_bowl" and info["seed"] == 3 and info["instruction"] == "put the red cube into the bowl"
    )
    assert len(probe.last["arm_left"].position) == 6 and len(probe.last["arm_left"].velocity) == 6
    assert np.allclose(_arm(probe, "left"), home_position()[:6], atol=0.01)
    assert 99.0 <= probe.last["gripper_left"].position[0] <= 100.0
    assert len(probe.last["torso"].position) == 3
    # feedback rate: the node publishes at its feedback_rate_hz (400 by default); on a loaded 2-core
    # machine it measured 197 Hz, so the check is the robot's own interface floor, 100 Hz (what the
    # preflight demands of the real vendor feedback), as the node measures it and as received
    n0, t0 = probe.count["arm_left"], time.monotonic()
    assert probe.spin_until(
        lambda: float(probe.diag_values().get("feedback_rate_hz", 0)) > 0 and time.monotonic() > t0 + 2.5, 6.0
    )
    rate = (probe.count["arm_left"] - n0) / (time.monotonic() - t0)
    assert float(probe.diag_values()["feedback_rate_hz"]) >= 100, probe.diag_values()
    assert rate > 100, f"feedback received at {rate:.0f} Hz"
    assert probe.spin_until(lambda: "poses" in probe.last and "success" in probe.last, 5.0)
    assert len(probe.last["poses"].poses) == len(info["objects"]) == 2
    assert probe.last["success"].data is False


@pytest.mark.realtime  # a 10 s wall-clock deadline on a shim stepping in real time: a fresh-clone CI beside
# other work (2026-12-25) had the arm 0.10 rad short at the deadline
def test_joint_and_gripper_targets_converge(shim):
    proc, probe, log = shim
    _wait_for_feedback(probe, log)
    ok = _drive_right_arm(probe)
    err = np.abs(_arm(probe, "right") - RIGHT_TARGET).max()
    assert ok, f"right arm error {err:.4f} rad, gripper {probe.last['gripper_right'].position[0]:.1f}"
    assert np.allclose(_arm(probe, "left"), home_position()[:6], atol=0.01)  # other arm untouched


def test_cameras_deliver_jpegs_of_the_configured_size(shim):
    _, probe, _ = shim
    assert probe.spin_until(lambda: all(c in probe.last for c in SIZES), 15.0), f"frames: {probe.count}"
    for cam, (w, h) in SIZES.items():
        msg = probe.last[cam]
        data = bytes(msg.data)
        hh, ww, _, _ = simplejpeg.decode_jpeg_header(data)
        assert (ww, hh) == (w, h), cam
        img = simplejpeg.decode_jpeg(data)
        assert img.shape == (h, w, 3) and img.std() > 3, cam
        assert msg.format.startswith("rgb8; jpeg") and msg.header.frame_id


def test_malformed_commands_are_rejected_and_the_node_keeps_running(shim):
    proc, probe, log = shim
    _wait_for_feedback(probe, log)
    assert _drive_right_arm(probe), "the right arm did not reach its good target first"
    held = _arm(probe, "right").copy()
    bad = [
        lambda: probe.send_arm("right", [0.1] * 5),  # wrong length
        lambda: probe.send_arm("right", [math.nan, 1.0, -1.0, 0.0, 0.0, 0.0]),
        lambda: probe.send_arm("right", [0.0, 1.0, -1.0, 9.0, 0.0, 0.0]),  # joint4 out of range
        lambda: probe.send_gripper("right", [150.0]),
    ]
    keys = [
        f"rejected {topics.command_arm('right')}:wrong_length",
        f"rejected {topics.command_arm('right')}:not_finite",
        f"rejected {topics.command_arm('right')}:out_of_range",
        f"rejected {topics.command_gripper('right')}:out_of_range",
    ]
    ok = probe.spin_until(lambda: all(k in probe.diag_values() for k in keys), 8.0, publish=lambda: [b() for b in bad])
    assert ok, f"diagnostics: {probe.diag_values()}"
    assert int(probe.diag_values()["rejected_total"]) >= 4
    assert probe.last["diag"].status[0].level == b"\x01"  # WARN
    assert proc.poll() is None
    n0 = probe.count["arm_right"]
    probe.spin_until(lambda: False, 0.5)
    assert probe.count["arm_right"] > n0 + 20, "feedback stopped after bad commands"
    assert np.abs(_arm(probe, "right") - held).max() < 0.01  # the last good target is held
    assert probe.last["gripper_right"].position[0] == pytest.approx(RIGHT_GRIPPER, abs=1.5)
    text = log.read_text()
    assert "rejected command on /motion_target/target_joint_state_arm_right" in text and "not_finite" in text
    assert text.count("wrong_length") <= 3, "warnings must be throttled"


def test_reset_service_restores_the_episode_and_sigint_exits_cleanly(shim):
    proc, probe, log = shim
    _wait_for_feedback(probe, log)
    assert _drive_right_arm(probe), "the right arm did not leave home before the reset"
    assert probe.reset.wait_for_service(timeout_sec=5.0)
    fut = probe.reset.call_async(Trigger.Request())
    assert probe.spin_until(fut.done, 10.0)
    answer = json.loads(fut.result().message)
    assert fut.result().success and answer["seed"] == 3
    assert probe.spin_until(lambda: np.allclose(_arm(probe, "right"), home_position()[7:13], atol=0.01), 5.0)
    probe.spin_until(lambda: False, 0.5)
    # the reset's stamp splits the feedback (eval ros keeps only this episode's messages by it):
    # everything stamped later is the home pose, the driven arm is stamped no later
    home = home_position()[7:13]
    after = [q for t, q in probe.right_arm if t > answer["reset_stamp"]]
    before = [q for t, q in probe.right_arm if t <= answer["reset_stamp"]]
    assert after and all(np.allclose(q, home, atol=0.01) for q in after)
    assert any(not np.allclose(q, home, atol=0.01) for q in before)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=10) == 0
