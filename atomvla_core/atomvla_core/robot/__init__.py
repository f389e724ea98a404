"""R1 Lite spec (14-D layout, limits, gripper units) and pinocchio kinematics.

The kinematics (pinocchio) are imported lazily: `from atomvla_core.robot import R1LiteKinematics`
works, but importing the spec alone does not load pinocchio.
"""

from typing import Any

from .spec import (  # noqa: F401
    ACTION_DIM,
    ARM_DOF,
    ARM_INDICES,
    GRIPPER_INDICES,
    JOINT_NAMES,
    LEFT_ARM,
    LEFT_GRIPPER,
    RIGHT_ARM,
    RIGHT_GRIPPER,
    SIDES,
    JointLimits,
    Side,
    arm_joint_names,
    arm_slice,
    finger_m_to_gripper,
    gripper_index,
    gripper_to_finger_m,
    home_position,
    load_joint_limits,
)
from .torso import TORSO_DEFAULT, TORSO_JOINT_NAMES  # noqa: F401

# the eager public names (mypy's strict no-implicit-reexport on this package); the kinematics are lazy, below
__all__ = [
    "ACTION_DIM",
    "ARM_DOF",
    "ARM_INDICES",
    "GRIPPER_INDICES",
    "JOINT_NAMES",
    "LEFT_ARM",
    "LEFT_GRIPPER",
    "RIGHT_ARM",
    "RIGHT_GRIPPER",
    "SIDES",
    "JointLimits",
    "Side",
    "arm_joint_names",
    "arm_slice",
    "finger_m_to_gripper",
    "gripper_index",
    "gripper_to_finger_m",
    "home_position",
    "load_joint_limits",
    "TORSO_DEFAULT",
    "TORSO_JOINT_NAMES",
]

_KINEMATICS = (
    "R1LiteKinematics",
    "IKResult",
    "KIN_JOINT_NAMES",
    "FRAME_NAMES",
    "GRIPPER_FRAMES",
    "GRASP_FRAMES",
    "CAMERA_FRAMES",
    "grasp_pose",
)


def __getattr__(name: str) -> Any:
    if name in _KINEMATICS:
        from . import kinematics

        return getattr(kinematics, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
