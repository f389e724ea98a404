"""What a demonstration recording holds: vendor topics, their types and QoS, ROS-free.

The names mirror atomvla_ros/topics.py (which core cannot import: it needs rclpy);
tests/unit/test_data_topics.py checks the two agree. Facts: r1lite_kinematics.yaml ros_interface.
"""

from __future__ import annotations

from dataclasses import dataclass

from .qos import LATCHED_QOS, VENDOR_QOS, QosProfile

JOINT_STATE = "sensor_msgs/msg/JointState"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
STRING = "std_msgs/msg/String"

SIDES = ("left", "right")
CAMERAS = ("head", "wrist_left", "wrist_right")

CAMERA_TOPICS = {
    "head": "/hdas/camera_head/left_raw/image_raw_color/compressed",
    "wrist_left": "/hdas/camera_wrist_left/color/image_raw/compressed",
    "wrist_right": "/hdas/camera_wrist_right/color/image_raw/compressed",
}


def feedback_arm(side: str) -> str:
    return f"/hdas/feedback_arm_{side}"


def feedback_gripper(side: str) -> str:
    return f"/hdas/feedback_gripper_{side}"


def command_arm(side: str) -> str:
    return f"/motion_target/target_joint_state_arm_{side}"


def command_gripper(side: str) -> str:
    return f"/motion_target/target_position_gripper_{side}"


INSTRUCTION = "/atomvla/instruction"


@dataclass(frozen=True)
class RecordedTopic:
    topic: str
    type_name: str
    qos: QosProfile
    role: str  # "camera/head", "feedback_arm/left", "command_gripper/right", "instruction"


def recording_topics(cameras: tuple[str, ...] = CAMERAS) -> tuple[RecordedTopic, ...]:
    """The default set `recorder_node` records and `extract_episode` reads."""
    out = [RecordedTopic(CAMERA_TOPICS[c], COMPRESSED_IMAGE, VENDOR_QOS, f"camera/{c}") for c in cameras]
    for side in SIDES:
        out.append(RecordedTopic(feedback_arm(side), JOINT_STATE, VENDOR_QOS, f"feedback_arm/{side}"))
        out.append(RecordedTopic(feedback_gripper(side), JOINT_STATE, VENDOR_QOS, f"feedback_gripper/{side}"))
        out.append(RecordedTopic(command_arm(side), JOINT_STATE, VENDOR_QOS, f"command_arm/{side}"))
        out.append(RecordedTopic(command_gripper(side), JOINT_STATE, VENDOR_QOS, f"command_gripper/{side}"))
    out.append(RecordedTopic(INSTRUCTION, STRING, LATCHED_QOS, "instruction"))
    return tuple(out)
