"""The R1 Lite as the policy sees it: the 14-D joint layout, limits and gripper units."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

Side = Literal["left", "right"]
SIDES: tuple[Side, Side] = ("left", "right")

ARM_DOF = 6
ACTION_DIM = 14


def arm_joint_names(side: Side) -> list[str]:
    return [f"{side}_arm_joint{i}" for i in range(1, ARM_DOF + 1)]


# [left_arm_joint1..6, left_gripper, right_arm_joint1..6, right_gripper]
JOINT_NAMES: tuple[str, ...] = tuple(
    arm_joint_names("left") + ["left_gripper"] + arm_joint_names("right") + ["right_gripper"]
)
LEFT_ARM = slice(0, 6)
LEFT_GRIPPER = 6
RIGHT_ARM = slice(7, 13)
RIGHT_GRIPPER = 13
GRIPPER_INDICES = (LEFT_GRIPPER, RIGHT_GRIPPER)
ARM_INDICES = tuple(range(0, 6)) + tuple(range(7, 13))


def arm_slice(side: Side) -> slice:
    return LEFT_ARM if side == "left" else RIGHT_ARM


def gripper_index(side: Side) -> int:
    return LEFT_GRIPPER if side == "left" else RIGHT_GRIPPER


# Gripper command unit: 0 (closed) .. 100 (open). Each finger's prismatic joint travels 0..0.05 m
# (finger_joint1 positive, finger_joint2 negative), so the opening per finger is linear in g.
GRIPPER_OPEN = 100.0
GRIPPER_CLOSED = 0.0
FINGER_STROKE_M = 0.05


def gripper_to_finger_m(g: float | np.ndarray) -> float | np.ndarray:
    """Vendor gripper unit (0..100) -> per-finger travel in metres (0..0.05), clipped to range."""
    m: float | np.ndarray = np.minimum(np.maximum(np.asarray(g, dtype=float), 0.0), 100.0) / 100.0 * FINGER_STROKE_M
    return m


def finger_m_to_gripper(m: float | np.ndarray) -> float | np.ndarray:
    """Per-finger travel in metres (0..0.05) -> vendor gripper unit (0..100), clipped to range."""
    g: float | np.ndarray = (
        np.minimum(np.maximum(np.asarray(m, dtype=float), 0.0), FINGER_STROKE_M) / FINGER_STROKE_M * 100.0
    )
    return g


@dataclass(frozen=True)
class JointLimits:
    """Limits in the 14-D order of JOINT_NAMES (arm rad-based, grippers in 0..100 units)."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray

    def clip(self, q: np.ndarray, margin: float | np.ndarray = 0.0) -> np.ndarray:
        # np.minimum/np.maximum: what np.clip computes, without its wrapper's cost (every control cycle)
        clipped: np.ndarray = np.minimum(np.maximum(q, self.lower + margin), self.upper - margin)
        return clipped

    def within(self, q: np.ndarray, margin: float | np.ndarray = 0.0) -> np.ndarray:
        return (q >= self.lower + margin) & (q <= self.upper - margin)


def default_joint_limits_path() -> Path:
    from robot_description import JOINT_LIMITS_PATH

    return JOINT_LIMITS_PATH


@lru_cache(maxsize=8)
def _load(path: str) -> JointLimits:
    with open(path) as f:
        doc = yaml.safe_load(f)
    table = doc.get("joint_limits") if isinstance(doc, dict) else None
    if not isinstance(table, dict):
        raise ValueError(f"{path}: expected a top-level 'joint_limits' mapping (ros2_control format)")
    missing = [n for n in JOINT_NAMES if n not in table]
    if missing:
        raise ValueError(f"{path}: no limits for joints {missing}")
    fields: dict[str, list[float]] = {
        k: [] for k in ("min_position", "max_position", "max_velocity", "max_acceleration", "max_jerk")
    }
    for n in JOINT_NAMES:
        entry = table[n]
        for flag, keys in (
            ("has_position_limits", ("min_position", "max_position")),
            ("has_velocity_limits", ("max_velocity",)),
            ("has_acceleration_limits", ("max_acceleration",)),
            ("has_jerk_limits", ("max_jerk",)),
        ):
            if not entry.get(flag, False):
                raise ValueError(f"{path}: joint {n} must set {flag}: true (the streamer needs every limit)")
            for k in keys:
                fields[k].append(float(entry[k]))
    arr = {k: np.asarray(v, dtype=float) for k, v in fields.items()}
    for k in ("max_velocity", "max_acceleration", "max_jerk"):
        if np.any(arr[k] <= 0):
            raise ValueError(f"{path}: {k} must be > 0 for every joint")
    if np.any(arr["min_position"] >= arr["max_position"]):
        raise ValueError(f"{path}: min_position must be below max_position for every joint")
    for v in arr.values():
        v.setflags(write=False)
    return JointLimits(
        names=JOINT_NAMES,
        lower=arr["min_position"],
        upper=arr["max_position"],
        max_velocity=arr["max_velocity"],
        max_acceleration=arr["max_acceleration"],
        max_jerk=arr["max_jerk"],
    )


def load_joint_limits(path: str | Path | None = None) -> JointLimits:
    """Safe operating limits from robot_description/config/joint_limits.yaml (or `path`)."""
    return _load(str(path or default_joint_limits_path()))


def home_position() -> np.ndarray:
    """A safe, comfortable 14-D start pose: elbows bent, grippers open, every joint inside limits."""
    arm = np.array([0.0, 1.2, -1.5, 0.0, 0.0, 0.0])
    return np.concatenate([arm, [GRIPPER_OPEN], arm, [GRIPPER_OPEN]])
