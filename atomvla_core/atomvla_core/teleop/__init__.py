"""Teleoperation: key/gamepad bindings and Cartesian jogging through the project's IK (ROS-free)."""

from .jogger import CartesianJogger, JogConfig, TeleopStatus
from .keymap import Jog, decode_key, help_lines

__all__ = ["CartesianJogger", "JogConfig", "Jog", "TeleopStatus", "decode_key", "help_lines"]
