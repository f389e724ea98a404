"""Live feed of the running stack into Foxglove (`atomvla viz` without a file).

Subscribes to the cameras, joint feedback and commands, the action chunk, the subtask, the
instruction and /diagnostics, and forwards them to atomvla_core.viz.VizBridge; /joints and /tf
go out at joints_rate_hz. Read-only: it publishes nothing on ROS. A message it cannot convert is
counted (`errors`; `atomvla viz` prints them when it stops) and dropped.
"""

from __future__ import annotations

from collections import Counter
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import CompressedImage, JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from atomvla_core.robot import SIDES, arm_slice, gripper_index
from atomvla_core.viz import VizBridge
from atomvla_core.viz.foxglove_bridge import diagnostic_status_dicts

from . import topics
from .conversions import msg_to_chunk, stamp_to_sec


class VizNode(Node):
    def __init__(self, bridge: VizBridge, joints_rate_hz: float = 20.0) -> None:
        super().__init__("atomvla_viz")
        self.bridge = bridge
        self.errors: Counter[str] = Counter()
        q = topics.VENDOR_QOS
        for cam, topic in topics.CAMERA_TOPICS.items():
            self.create_subscription(CompressedImage, topic, partial(self._on_camera, cam), q)
        for s in SIDES:
            self.create_subscription(
                JointState, topics.feedback_arm(s), partial(self._on_joints, "fb", arm_slice(s)), q
            )
            self.create_subscription(
                JointState, topics.feedback_gripper(s), partial(self._on_joints, "fb", gripper_index(s)), q
            )
            self.create_subscription(
                JointState, topics.command_arm(s), partial(self._on_joints, "cmd", arm_slice(s)), q
            )
            self.create_subscription(
                JointState, topics.command_gripper(s), partial(self._on_joints, "cmd", gripper_index(s)), q
            )
        self.create_subscription(JointTrajectory, topics.ACTION_CHUNK, self._on_chunk, topics.RELIABLE_QOS)
        self.create_subscription(String, topics.SUBTASK, self._on_subtask, topics.LATCHED_QOS)
        self.create_subscription(String, topics.INSTRUCTION, self._on_instruction, topics.LATCHED_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.DIAGNOSTICS_QOS)
        self.create_timer(1.0 / joints_rate_hz, self._on_timer)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _guard(self, what: str, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as e:  # one bad message never stops the view
            self.errors[what] += 1
            if self.errors[what] == 1:
                self.get_logger().warning(f"dropping a {what} message it cannot show: {e!r}")

    def _on_camera(self, cam: str, msg: CompressedImage) -> None:
        self._guard(
            "camera",
            self.bridge.camera,
            cam,
            bytes(msg.data),
            stamp_to_sec(msg.header.stamp),
            msg.format or "jpeg",
            self._now(),  # the timeline: receive time on this node's clock, like every other channel
        )

    def _on_joints(self, kind: str, index, msg: JointState) -> None:
        n = 6 if isinstance(index, slice) else 1
        values = np.asarray(msg.position, dtype=float)[:n]
        if values.size != n:
            self.errors["joints"] += 1
            return
        fn = self.bridge.joint_feedback if kind == "fb" else self.bridge.joint_command
        self._guard("joints", fn, index, values, stamp_to_sec(msg.header.stamp))

    def _on_chunk(self, msg: JointTrajectory) -> None:
        def show() -> None:
            positions, stamp, tfs, names = msg_to_chunk(msg)
            self.bridge.chunk(positions, stamp, tfs, self._now(), names)

        self._guard("chunk", show)

    def _on_subtask(self, msg: String) -> None:
        self._guard("subtask", self.bridge.subtask, msg.data, self._now())

    def _on_instruction(self, msg: String) -> None:
        self._guard("instruction", self.bridge.instruction, msg.data, self._now())

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self._guard("diagnostics", lambda: self.bridge.diagnostics(diagnostic_status_dicts(msg.status), self._now()))

    def _on_timer(self) -> None:
        self._guard("joints", self.bridge.publish_joints, self._now())
