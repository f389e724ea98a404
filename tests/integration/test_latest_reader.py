"""LatestReader over real rclpy/DDS: take() gives the newest message once, and the owner's
executor never dispatches the reader's topics (their work is not paid per message)."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from atomvla_ros import topics
from atomvla_ros.latest_reader import LatestReader

pytestmark = [pytest.mark.ros]

# reliable so no sample is lost on loopback and "the newest" is well defined in the test
QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)


def _take_within(reader: LatestReader, key: str, timeout: float = 5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = reader.take(key)
        if m is not None:
            return m
        time.sleep(0.01)
    return None


def test_take_returns_only_the_newest_message_once(ros_node) -> None:
    topic = f"/test_latest_{time.monotonic_ns() % 100000}"
    pub = ros_node.create_publisher(JointState, topic, QOS)
    reader = LatestReader(ros_node)
    try:
        reader.subscribe("fb", JointState, topic, QOS)
        end = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.02)
        assert pub.get_subscription_count() == 1, "the reader's subscription was not matched"
        assert reader.take("fb") is None  # nothing published yet
        for i in range(50):
            pub.publish(JointState(position=[float(i)]))
        time.sleep(0.3)
        # the owner's executor runs and must not see the reader's topic
        for _ in range(20):
            rclpy.spin_once(ros_node, timeout_sec=0.01)
        assert all(s.topic_name != topic for s in ros_node.subscriptions)
        m = _take_within(reader, "fb")
        assert m is not None and list(m.position) == [49.0], "take() must give the newest message"
        assert reader.take("fb") is None, "a message is taken once"
        assert 1 <= reader.taken <= 50
        pub.publish(JointState(position=[7.0]))
        m = _take_within(reader, "fb")
        assert m is not None and list(m.position) == [7.0]
    finally:
        reader.destroy()


def test_best_effort_vendor_topic_and_duplicate_key(ros_node) -> None:
    topic = f"/test_latest_be_{time.monotonic_ns() % 100000}"
    pub = ros_node.create_publisher(JointState, topic, topics.VENDOR_QOS)
    reader = LatestReader(ros_node)
    try:
        reader.subscribe("arm", JointState, topic, topics.VENDOR_QOS)
        with pytest.raises(ValueError, match="already subscribed"):
            reader.subscribe("arm", JointState, topic, topics.VENDOR_QOS)
        got = None
        end = time.monotonic() + 5.0
        while got is None and time.monotonic() < end:  # best effort: publish until one gets through
            pub.publish(JointState(position=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
            time.sleep(0.02)
            got = reader.take("arm")
        assert got is not None and len(got.position) == 6
    finally:
        reader.destroy()


def test_joint_feedback_reader_calls_back_per_side_with_the_newest(ros_node) -> None:
    from atomvla_core.robot import SIDES

    from atomvla_ros.latest_reader import JointFeedbackReader

    pubs = {
        (kind, s): ros_node.create_publisher(
            JointState, (topics.feedback_arm if kind == "arm" else topics.feedback_gripper)(s), topics.VENDOR_QOS
        )
        for kind in ("arm", "gripper")
        for s in SIDES
    }
    reader = JointFeedbackReader(ros_node)
    got: dict[tuple[str, str], list[float]] = {}
    try:
        end = time.monotonic() + 10.0
        while len(got) < 4 and time.monotonic() < end:  # best effort: publish until all four get through
            for (kind, s), p in pubs.items():
                p.publish(JointState(position=[float(len(kind)), 1.0 if s == "left" else 2.0]))
            time.sleep(0.02)
            reader.take_feedback(
                lambda s, m: got.__setitem__(("arm", s), list(m.position)),
                lambda s, m: got.__setitem__(("gripper", s), list(m.position)),
            )
        assert got == {
            ("arm", "left"): [3.0, 1.0],
            ("arm", "right"): [3.0, 2.0],
            ("gripper", "left"): [7.0, 1.0],
            ("gripper", "right"): [7.0, 2.0],
        }
    finally:
        reader.destroy()
