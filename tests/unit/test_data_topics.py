"""The three statements of the vendor interface agree: the facts file (robot_description's copy of
r1lite_kinematics.yaml `ros_interface`), the ROS side's atomvla_ros/topics.py and the ROS-free
atomvla_core/data/recording_topics.py (what sim collect writes and extraction reads)."""

from __future__ import annotations

import pytest
import yaml
from robot_description import ROOT
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

import atomvla_core.data.recording_topics as core
from atomvla_core.data import qos as core_qos
from atomvla_core.runtime.preflight import ESTOP_TOPIC
from atomvla_ros import topics as ros

FACTS = yaml.safe_load((ROOT / "config" / "r1lite_kinematics.yaml").read_text())["ros_interface"]


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize(
    ("kind", "name", "fn"),
    [
        ("feedback", "arm", "feedback_arm"),
        ("feedback", "gripper", "feedback_gripper"),
        ("command", "arm", "command_arm"),
        ("command", "gripper", "command_gripper"),
    ],
)
def test_joint_topics_agree_with_the_facts_file(side, kind, name, fn):
    fact = FACTS[kind][name]
    expected = fact["topic"].format(side=side)
    assert getattr(core, fn)(side) == getattr(ros, fn)(side) == expected
    assert fact["type"] == core.JOINT_STATE
    role = f"{fn}/{side}"
    recorded = {t.role: t for t in core.recording_topics()}
    assert recorded[role].topic == expected and recorded[role].type_name == fact["type"]


def test_camera_topics_and_torso_agree_with_the_facts_file():
    facts = {name: c["topic"] for name, c in FACTS["cameras"].items()}
    assert core.CAMERA_TOPICS == ros.CAMERA_TOPICS == facts
    assert set(core.CAMERAS) == set(ros.CAMERAS) == set(facts)
    assert all(c["type"] == core.COMPRESSED_IMAGE for c in FACTS["cameras"].values())
    assert ros.FEEDBACK_TORSO == FACTS["feedback"]["torso"]["topic"]
    assert core.INSTRUCTION == ros.INSTRUCTION
    assert ros.ESTOP == ESTOP_TOPIC  # what the preflight looks for is what the streamer listens to


def test_vendor_qos_is_the_facts_files_on_both_sides():
    # the facts file says it in words: "BEST_EFFORT, KEEP_LAST depth 1, VOLATILE"
    words = FACTS["qos"].upper()
    assert "BEST_EFFORT" in words and "KEEP_LAST DEPTH 1" in words and "VOLATILE" in words
    q = ros.VENDOR_QOS
    assert (q.reliability, q.history, q.depth, q.durability) == (
        ReliabilityPolicy.BEST_EFFORT,
        HistoryPolicy.KEEP_LAST,
        1,
        DurabilityPolicy.VOLATILE,
    )
    c = core_qos.VENDOR_QOS
    assert (c.reliability, c.history, c.depth, c.durability) == ("best_effort", "keep_last", 1, "volatile")
    lq, lc = ros.LATCHED_QOS, core_qos.LATCHED_QOS
    assert lq.durability == DurabilityPolicy.TRANSIENT_LOCAL and lc.durability == "transient_local"
    assert lq.reliability == ReliabilityPolicy.RELIABLE and lc.reliability == "reliable"
