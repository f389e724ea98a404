"""Joint-space waypoint motion for demos and smoke tests of a robot interface (sim or real).

`WaypointTrajectory` goes from a start pose through 14-D waypoints with a cosine (smooth-start,
smooth-stop) profile per segment, each segment long enough that no joint exceeds
`speed_fraction` of its safe velocity limit, then holds each waypoint for `hold_s`.
`demo_waypoints()` moves both arms forward, closes and opens the grippers, turns the wrists and
returns home: poses that stay clear of the table and of each other in the cube_to_bowl scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from atomvla_core.robot import ACTION_DIM, JointLimits, arm_slice, gripper_index, home_position


@dataclass(frozen=True)
class Waypoint:
    name: str
    q: tuple[float, ...]  # 14-D, JOINT_NAMES order
    hold_s: float = 0.6


def _pose(left_arm: list[float], right_arm: list[float], grip_left: float, grip_right: float) -> tuple[float, ...]:
    q = np.zeros(ACTION_DIM)
    q[arm_slice("left")], q[arm_slice("right")] = left_arm, right_arm
    q[gripper_index("left")], q[gripper_index("right")] = grip_left, grip_right
    return tuple(float(x) for x in q)


def demo_waypoints() -> list[Waypoint]:
    # the arm chains are identical (not mirrored), so the right arm's joint1/5/6 take the opposite sign
    fwd_l, fwd_r = [0.25, 0.9, -1.0, 0.5, 0.0, 0.0], [-0.25, 0.9, -1.0, 0.5, 0.0, 0.0]
    turn_l, turn_r = [0.25, 0.9, -1.0, 0.5, 0.6, 1.2], [-0.25, 0.9, -1.0, 0.5, -0.6, -1.2]
    home = home_position()
    return [
        Waypoint("reach_forward", _pose(fwd_l, fwd_r, 100.0, 100.0)),
        Waypoint("close_grippers", _pose(fwd_l, fwd_r, 0.0, 0.0)),
        Waypoint("turn_wrists", _pose(turn_l, turn_r, 0.0, 0.0)),
        Waypoint("open_grippers", _pose(turn_l, turn_r, 100.0, 100.0)),
        Waypoint("home", tuple(float(x) for x in home)),
    ]


@dataclass(frozen=True)
class _Segment:
    t0: float
    move_s: float
    hold_s: float
    q_from: np.ndarray
    q_to: np.ndarray

    @property
    def t_end(self) -> float:
        return self.t0 + self.move_s + self.hold_s


class WaypointTrajectory:
    def __init__(
        self,
        start: np.ndarray,
        waypoints: list[Waypoint],
        limits: JointLimits,
        speed_fraction: float = 0.6,
        min_move_s: float = 0.3,
    ) -> None:
        if not 0 < speed_fraction <= 1:
            raise ValueError(f"speed_fraction must be in (0, 1], got {speed_fraction}")
        q = np.asarray(start, dtype=float)
        if q.shape != (ACTION_DIM,):
            raise ValueError(f"start must be 14-D (JOINT_NAMES order), got shape {q.shape}")
        self.waypoints = list(waypoints)
        self.segments: list[_Segment] = []
        t = 0.0
        vmax = limits.max_velocity * speed_fraction
        for wp in self.waypoints:
            target = np.asarray(wp.q, dtype=float)
            if not np.all(limits.within(target)):
                bad = [limits.names[i] for i in np.flatnonzero(~limits.within(target))]
                raise ValueError(f"waypoint {wp.name!r} is outside the joint limits at {bad}")
            # cosine profile: peak speed = pi/2 * delta / T
            move = max(min_move_s, float(np.max(math.pi / 2 * np.abs(target - q) / vmax)))
            self.segments.append(_Segment(t, move, wp.hold_s, q, target))
            t += move + wp.hold_s
            q = target
        self.duration = t

    def target(self, t: float) -> np.ndarray:
        """The commanded 14-D pose at time t (s) after the start."""
        for seg in self.segments:
            if t < seg.t_end:
                s = min(max((t - seg.t0) / seg.move_s, 0.0), 1.0)
                return seg.q_from + (seg.q_to - seg.q_from) * (1 - math.cos(math.pi * s)) / 2
        return self.segments[-1].q_to.copy() if self.segments else np.zeros(ACTION_DIM)

    def check_times(self) -> list[tuple[int, float]]:
        """(waypoint index, time) at the end of each hold: when to compare feedback to the waypoint."""
        return [(i, seg.t_end) for i, seg in enumerate(self.segments)]
