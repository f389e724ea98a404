"""The embodiments a policy can be trained for: what its state and action vectors hold.

- galaxea_r1_lite: the R1 Lite's 14 joints (JOINT_NAMES: arm radians, grippers 0..100), state and
  action alike; the three cameras head, wrist_left, wrist_right.
- libero_panda: LIBERO's Franka Panda as its benchmark drives it. State 8-D: EEF position (m), the
  axis-angle of the EEF quaternion (rad), the two finger joint positions (m). Action 7-D OSC_POSE:
  scaled EEF deltas (dx dy dz droll dpitch dyaw, each in -1..1) and the gripper, -1 open / +1 close.
  Cameras "image" (agent view) and "wrist_image", the names of LeRobot's LIBERO datasets.

A dimension with a fixed range (the grippers' commands) is normalised by that range, not by the
data's statistics, so a dataset where it never moved still normalises sensibly; the unnormalised
output is clipped to it. `relative` lists the action dims a "delta" action mode may express
relative to s_t (the R1 Lite's arm joints; the Panda's actions are deltas already).
"""

from __future__ import annotations

from dataclasses import dataclass

from .spec import ARM_INDICES, GRIPPER_CLOSED, GRIPPER_INDICES, GRIPPER_OPEN, JOINT_NAMES


@dataclass(frozen=True)
class Embodiment:
    name: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    cameras: tuple[str, ...]
    fixed_state: dict[int, tuple[float, float]]  # state dim -> (lo, hi) it is normalised by
    fixed_action: dict[int, tuple[float, float]]  # action dim -> (lo, hi), outputs clipped to it
    relative: tuple[int, ...]  # action dims a "delta" action mode makes relative to s_t

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)


_GRIP = {i: (GRIPPER_CLOSED, GRIPPER_OPEN) for i in GRIPPER_INDICES}

R1_LITE = Embodiment(
    name="galaxea_r1_lite",
    state_names=JOINT_NAMES,
    action_names=JOINT_NAMES,
    cameras=("head", "wrist_left", "wrist_right"),
    fixed_state=dict(_GRIP),
    fixed_action=dict(_GRIP),
    relative=tuple(ARM_INDICES),
)

LIBERO_PANDA = Embodiment(
    name="libero_panda",
    state_names=("eef_x", "eef_y", "eef_z", "eef_ax", "eef_ay", "eef_az", "finger_left", "finger_right"),
    action_names=("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"),
    cameras=("image", "wrist_image"),
    fixed_state={},
    fixed_action={6: (-1.0, 1.0)},
    relative=(),
)

EMBODIMENTS: dict[str, Embodiment] = {e.name: e for e in (R1_LITE, LIBERO_PANDA)}


def get_embodiment(name: str) -> Embodiment:
    try:
        return EMBODIMENTS[name]
    except KeyError:
        raise ValueError(f"unknown embodiment {name!r}; known: {', '.join(EMBODIMENTS)}") from None
