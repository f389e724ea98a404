"""Topics read on demand, newest message only, for nodes that need the current state rather than
every sample of a fast stream.

The R1 Lite publishes joint feedback at > 400 Hz on four topics. With rclpy every delivered
message is one executor iteration in Python (wait set rebuilt, callback dispatched): on the
2-core machine `atomvla eval ros` runs on, the policy, monitor, streamer and eval processes spent
about a quarter of a core each on feedback they then overwrote, and the policy's
observation-to-chunk latency was 4x its inference time. A LatestReader keeps these
subscriptions on a second node that is never spun: DDS keeps the newest sample (depth 1) and
`take()` deserialises only that one, when the owner asks (the control cycle, the next inference,
the monitor's update). Work per cycle is then bounded by the number of topics, not their rates.

Topic remappings given on the command line (--ros-args -r) apply to the reader's node as well.
"""

from __future__ import annotations

from typing import Any, Callable

import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import JointState

from atomvla_core.robot import SIDES

from . import topics


class LatestReader:
    def __init__(self, owner: Node) -> None:
        # a second node in the owner's context: its subscriptions are in no executor's wait set
        self._node = rclpy.create_node(
            f"{owner.get_name()}_latest",
            namespace=owner.get_namespace(),
            context=owner.context,
            enable_rosout=False,
            start_parameter_services=False,
        )
        self._subs: dict[str, Any] = {}
        self.taken = 0  # messages taken (a test can tell that messages flowed)

    def subscribe(self, key: str, msg_type: type, topic: str, qos: QoSProfile) -> None:
        """Start keeping the newest message of `topic` (QoS as the publisher needs, history forced
        to keep-last 1: an older sample is never wanted)."""
        if key in self._subs:
            raise ValueError(f"LatestReader: key {key!r} already subscribed")
        q = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=qos.reliability,
            durability=qos.durability,
        )
        self._subs[key] = self._node.create_subscription(msg_type, topic, lambda _m: None, q)

    def take(self, key: str) -> Any | None:
        """The newest message received since the last take of `key`, or None if none arrived."""
        sub = self._subs[key]
        newest = None
        with sub.handle:
            while True:  # depth 1 keeps one sample; the loop only guards a middleware that keeps more
                got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                newest = got[0]
                self.taken += 1
        return newest

    def destroy(self) -> None:
        self._node.destroy_node()


class JointFeedbackReader(LatestReader):
    """The R1 Lite's four joint-feedback topics (arm and gripper of each side), newest sample only:
    `take_feedback(on_arm, on_gripper)` calls on_arm(side, msg) / on_gripper(side, msg) for each topic that
    delivered since the previous call."""

    def __init__(self, owner: Node, qos: QoSProfile = topics.VENDOR_QOS) -> None:
        super().__init__(owner)
        for side in SIDES:
            self.subscribe(f"arm_{side}", JointState, topics.feedback_arm(side), qos)
            self.subscribe(f"gripper_{side}", JointState, topics.feedback_gripper(side), qos)

    def take_feedback(self, on_arm: Callable[[str, Any], None], on_gripper: Callable[[str, Any], None]) -> None:
        for side in SIDES:
            if (m := self.take(f"arm_{side}")) is not None:
                on_arm(side, m)
            if (m := self.take(f"gripper_{side}")) is not None:
                on_gripper(side, m)
