"""Topic names, message types and QoS of the vendor interface and of AtomVLA's own topics.

Vendor facts: shared/reference/r1lite_kinematics.yaml (`ros_interface`). Every node takes its
names and QoS from here, so the shim, the real robot and the stack cannot drift apart.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SIDES = ("left", "right")
CAMERAS = ("head", "wrist_left", "wrist_right")


# ---- vendor interface (HDAS feedback, motion_target commands, cameras)
def feedback_arm(side: str) -> str:
    return f"/hdas/feedback_arm_{side}"


def feedback_gripper(side: str) -> str:
    return f"/hdas/feedback_gripper_{side}"


FEEDBACK_TORSO = "/hdas/feedback_torso"


def command_arm(side: str) -> str:
    return f"/motion_target/target_joint_state_arm_{side}"


def command_gripper(side: str) -> str:
    return f"/motion_target/target_position_gripper_{side}"


CAMERA_TOPICS = {
    "head": "/hdas/camera_head/left_raw/image_raw_color/compressed",
    "wrist_left": "/hdas/camera_wrist_left/color/image_raw/compressed",
    "wrist_right": "/hdas/camera_wrist_right/color/image_raw/compressed",
}

# Vendor clients use BEST_EFFORT, KEEP_LAST 1, VOLATILE in both directions.
VENDOR_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.VOLATILE,
)


# Shadow mode (`atomvla run robot --shadow`): the streamer publishes what it would command here,
# under the same names prefixed, and nothing on the vendor command topics.
SHADOW_PREFIX = "/atomvla/shadow"


def shadow(topic: str) -> str:
    return SHADOW_PREFIX + topic


# ---- AtomVLA internal topics
def camera_image(name: str) -> str:
    return f"/atomvla/camera/{name}/image"


ACTION_CHUNK = "/atomvla/action_chunk"
INSTRUCTION = "/atomvla/instruction"
SUBTASK = "/atomvla/subtask"
ESTOP = "/atomvla/estop"
DIAGNOSTICS = "/diagnostics"

# Ground truth from the simulator only (tests, evaluation).
SIM_OBJECT_POSES = "/sim/object_poses"
SIM_TASK_SUCCESS = "/sim/task_success"
SIM_TASK_INFO = "/sim/task_info"
# JSON {"episode", "sim_time", "success"} at the ground-truth rate: the episode tag lets an
# evaluator ignore messages of the previous episode still in transit after a reset.
SIM_EPISODE_STATE = "/sim/episode_state"

# Frames and chunks: reliable, shallow queue (a late chunk is worthless, a lost one costs a cycle).
RELIABLE_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=2,
    durability=DurabilityPolicy.VOLATILE,
)
# Instruction and subtask: latched, so a node that starts late still gets the current one.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
ESTOP_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    durability=DurabilityPolicy.VOLATILE,
)
# /clock (sim time): what rclpy's TimeSource subscribes with; the latest tick is all that counts.
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
DIAGNOSTICS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10)
