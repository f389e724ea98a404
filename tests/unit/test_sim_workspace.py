"""The sampling regions of the task workspace are reachable (pinocchio IK, default torso pose):
gripper pointing down at grasp height with the yaw range a cube needs, and higher up for the lift
and the release over a raised bowl."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.robot import home_position
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.sim import Workspace


def _down(yaw: float) -> np.ndarray:
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return np.stack([x, y, np.cross(x, y)], axis=1)


@pytest.mark.parametrize("side", ["left", "right"])
def test_extended_region_is_reachable_from_above(side):
    kin, ws = R1LiteKinematics(), Workspace()
    region = ws.region(side, extended=True)
    rng = np.random.default_rng(1)
    pts = [region.sample(rng) for _ in range(8)]
    # plus the far rim of the reach disc, where failures would show first
    cx, cy = region.reach_centre
    for a in np.deg2rad([-30.0, 0.0, 30.0]):
        p = np.array([cx + region.reach_radius * np.cos(a), cy + region.reach_radius * np.sin(a)])
        if region.contains(p + (np.array([cx, cy]) - p) * 1e-6):
            pts.append(p)
    top = ws.table.height
    failures = []
    for xy in pts:
        for dz, yaws in ((0.02, (-0.6, 0.0, 0.6)), (0.12, (0.0,)), (0.22, (0.0,))):
            for yaw in yaws:
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = _down(yaw), [xy[0], xy[1], top + dz]
                r = kin.ik(side, T, home_position(), restarts=6)
                if not r.success:
                    failures.append((xy.round(3).tolist(), dz, yaw, round(r.pos_err, 4)))
    assert not failures, f"unreachable workspace points (xy, height above table, yaw, err): {failures}"


def test_nominal_regions_lie_inside_extended_ones_and_on_the_table():
    ws = Workspace()
    rng = np.random.default_rng(0)
    for side in ("left", "right"):
        for _ in range(200):
            xy = ws.region(side).sample(rng)
            assert ws.region(side, extended=True).contains(xy)
            assert ws.table.top_region.contains(xy, margin=0.075)  # a bowl there stays on the table
            assert (xy[1] > 0) == (side == "left")
