"""The R1 Lite torso as this stack uses it: three pitch joints held at a fixed table-top pose.

The policy's 14-D action does not move the torso; the sim holds it at TORSO_DEFAULT with
position actuators (MJCF actuators torso_joint1..3) and the kinematics take it as a parameter.
Note: the real robot's /hdas/feedback_torso reports 4 values while the URDF chain has 3 joints
(see robot_description/README.md); nothing here interprets that message.
"""

from __future__ import annotations

import numpy as np
from robot_description.geometry import TORSO_DEFAULT as _TORSO_DEFAULT

TORSO_JOINT_NAMES: tuple[str, str, str] = ("torso_joint1", "torso_joint2", "torso_joint3")

# [torso_joint1, torso_joint2, torso_joint3] in rad (read-only).
TORSO_DEFAULT: np.ndarray = np.asarray(_TORSO_DEFAULT, dtype=float)
TORSO_DEFAULT.setflags(write=False)
