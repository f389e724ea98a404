"""Modelling choices shared by the generator (URDF/MJCF) and the kinematics library.

These numbers are not in the vendor facts file: they describe the primitive gripper model
(robot_description/scripts/generate.py builds the finger pads around them).
"""

from __future__ import annotations

# Grasp centre: the point midway between the two finger pads, in the *_gripper_link frame.
# The fingers sit at x = 0.03689 (facts file); the 4 cm pads are centred 8 mm further out.
GRASP_CENTRE_IN_GRIPPER: tuple[float, float, float] = (0.045, 0.0, 0.0)

# Pad inner faces meet at y = 0 when the finger joints are at 0 (vendor gripper unit 0 = closed),
# so the gap between the pads is 2 * finger travel: 0 .. 0.10 m for 0..100.
PAD_HALF_SIZE: tuple[float, float, float] = (0.02, 0.002, 0.015)

# MuJoCo camera parameters (vertical field of view, degrees). Head: the stereo head's left colour
# camera at 1280x720; wrist: RealSense D405 colour (about 87 x 58 deg).
HEAD_CAMERA_FOVY_DEG = 70.0
WRIST_CAMERA_FOVY_DEG = 58.0

# Default torso pose [torso_joint1, torso_joint2, torso_joint3] (rad) for table-top work: knee
# back, hip forward, chest pitched slightly forward, so both grippers reach a table in front of
# the robot from above. atomvla_core.robot.torso re-exports it; the MJCF "home" keyframe uses it.
TORSO_DEFAULT: tuple[float, float, float] = (-0.4, 0.6, -0.5)
