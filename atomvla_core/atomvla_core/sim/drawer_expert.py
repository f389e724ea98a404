"""Scripted drawer expert: open a cabinet's drawer by its handle, optionally put an object into it
and close it again. Built from PickPlaceExpert's segments (minimum-jerk joint moves, straight
Cartesian lines by IK, the same speed budget), so its demos move like the pick-and-place ones.

    expert = DrawerExpert(kin, ExpertConfig(object_name="red cube", target_name="drawer"))
    plan = expert.plan(q, "left", handle_T, pull)                # open_drawer
    plan = expert.plan(q, "left", handle_T, pull, cube_T, inside_T)  # drawer_tidy: open, place, close

handle_T  4x4 pose of the handle bar's centre, x along the drawer's pull-out direction reversed
          (the cabinet's x axis: the drawer opens towards -x), z up.
pull      how far to pull the drawer out (m).
cube_T    the object to put in (its grasp aim, as PickPlaceExpert takes it).
inside_T  where the object should rest, in the drawer's closed-position frame: it is moved by
          `pull` with the drawer before the place is planned.

The handle is grasped from above with the fingers opening along the pull axis, so pulling and
pushing press a finger against the bar instead of relying on friction; the gripper opens only to
`handle_opening` for it and to let go of it, so the inner finger fits between the bar and the
drawer's front plate, and opens fully on the way up.
Phases: approach, descend, close, pull, open, retreat [, the eight pick-and-place phases, then
approach_handle, descend_handle, regrasp, push, release, retreat_handle].
Subtasks: open_drawer "Move arm to the drawer handle" (approach, descend), "Open the drawer"; drawer_tidy
"Open the drawer", "Pick up the <object>", "Place the <object> into the drawer", "Close the drawer".
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from atomvla_core.robot.kinematics import grasp_pose
from atomvla_core.robot.spec import GRIPPER_CLOSED, GRIPPER_OPEN, Side, gripper_index

from .expert import ExpertPlan, PickPlaceExpert, PlanningError, _pose


class DrawerExpert(PickPlaceExpert):
    handle_opening = 55.0  # gripper units: 5.5 cm between the pads around a 1.2 cm bar
    handle_pregrasp = 0.12  # m above the handle where its grasp starts (a raised cabinet's handle is
    # 18 cm above the table: the item's 20 cm, ExpertConfig.pregrasp_height, would be out of reach)

    def plan(  # type: ignore[override]
        self,
        q_now: np.ndarray,
        side: Side,
        handle_pose: np.ndarray,
        pull: float,
        object_pose: np.ndarray | None = None,
        inside_pose: np.ndarray | None = None,
        torso: Sequence[float] | None = None,
    ) -> ExpertPlan:
        cfg = self.cfg
        if not 0.0 < float(pull) < 0.3:
            raise PlanningError(f"pull={pull}: give the drawer's opening in metres (0 < pull < 0.3)")
        if (object_pose is None) != (inside_pose is None):
            raise PlanningError("give both object_pose and inside_pose (drawer_tidy) or neither (open_drawer)")
        q_start = self._start(q_now, side)
        handle = _pose(handle_pose, "handle_pose")
        out_dir = -handle[:3, 0]  # the drawer comes out along the cabinet's -x
        segs, q, grasp_T = self._handle_move(q_start, side, handle, pull * out_dir, torso, "")
        release_T = grasp_T
        if object_pose is None:  # 2-5 subtasks (method.md): reaching the handle, then the opening
            reach_end = len(segs[0][1]) + len(segs[1][1]) - 1
            labels: list[tuple[str, int | None]] = [
                (f"Move arm to the {cfg.target_name} handle", reach_end),
                (f"Open the {cfg.target_name}", None),
            ]
        else:
            labels = [(f"Open the {cfg.target_name}", sum(len(f) for _, f in segs) - 1)]
            assert inside_pose is not None
            inside = _pose(inside_pose, "inside_pose").copy()
            inside[:3, 3] += pull * out_dir
            pp, q, _, release_T = self.pick_place_segments(q, side, _pose(object_pose, "object_pose"), inside, torso)
            n0 = sum(len(f) for _, f in segs)
            pick_end = n0 + sum(len(f) for _, f in pp[:4]) - 1
            segs += pp
            labels += [(f"Pick up the {cfg.object_name}", pick_end)]
            labels += [(f"Place the {cfg.object_name} into the {cfg.target_name}", sum(len(f) for _, f in segs) - 1)]
            opened = handle.copy()
            opened[:3, 3] += pull * out_dir
            close, q, _ = self._handle_move(q, side, opened, -pull * out_dir, torso, "_handle")
            segs += close
            labels += [(f"Close the {cfg.target_name}", None)]
        return self.assemble(q_start, side, segs, labels, grasp_T, release_T)

    def _handle_move(
        self, q: np.ndarray, side: Side, handle: np.ndarray, move: np.ndarray, torso, suffix: str
    ) -> tuple[list[tuple[str, np.ndarray]], np.ndarray, np.ndarray]:
        """Grasp the handle from above, move it by `move` (a straight line), let go and rise."""
        cfg = self.cfg
        up = np.array([0.0, 0.0, 1.0])
        gi = gripper_index(side)
        grasp_T, q_pre = self._handle_grasp(q, side, handle, torso)
        pulling = float(np.dot(move, handle[:3, 0])) < 0
        names = (
            ("approach", "descend", "close", "pull", "open", "retreat")
            if not suffix
            else (
                "approach" + suffix,
                "descend" + suffix,
                "regrasp",
                "pull" if pulling else "push",
                "release",
                "retreat" + suffix,
            )
        )
        segs: list[tuple[str, np.ndarray]] = []
        q_pre[gi] = self.handle_opening
        segs.append((names[0], self._joint_segment(q, q_pre)))
        descend, q = self._line(q_pre, side, grasp_T, -self.handle_pregrasp * up, torso, "descend to the handle")
        segs.append((names[1], descend))
        segs.append((names[2], self._gripper_segment(q, gi, GRIPPER_CLOSED)))
        q = segs[-1][1][-1].copy()
        line, q = self._line(q, side, grasp_T, move, torso, "move the drawer", start_offset=np.zeros(3))
        segs.append((names[3], line))
        # let go only as wide as the grasp came in: a full opening pushed the inner finger into the
        # drawer's front plate and shoved the drawer 2 cm back; the rest of the opening once the
        # fingers have risen past the plate's top edge (the last 40 % of the retreat)
        segs.append((names[4], self._gripper_segment(q, gi, self.handle_opening)))
        q = segs[-1][1][-1].copy()
        end = grasp_T.copy()
        end[:3, 3] += move
        retreat, q = self._line(q, side, end, cfg.retreat_height * up, torso, "retreat", start_offset=np.zeros(3))
        k0 = int(0.6 * len(retreat))
        retreat[k0:, gi] = (
            self.handle_opening + (GRIPPER_OPEN - self.handle_opening) * np.linspace(0, 1, len(retreat) - k0 + 1)[1:]
        )
        q = retreat[-1].copy()
        segs.append((names[5], retreat))
        return segs, q, grasp_T

    def _handle_grasp(self, q: np.ndarray, side: Side, handle: np.ndarray, torso) -> tuple[np.ndarray, np.ndarray]:
        """Top-down grasp of the bar with the finger axis along the cabinet's x (either way round):
        the reachable one whose pre-grasp is nearest the current arm pose."""
        cfg = self.cfg
        yaw = float(np.arctan2(handle[1, 0], handle[0, 0]))
        best = None
        for heading in (yaw + np.pi / 2, yaw - np.pi / 2):
            G = grasp_pose(tuple(handle[:3, 3]), np.pi / 2, heading)
            pre = G.copy()
            pre[2, 3] += self.handle_pregrasp
            r_pre = self.kin.ik(side, pre, q, torso=torso, restarts=cfg.ik_restarts)
            if not r_pre.success or not self.kin.ik(side, G, r_pre.q, torso=torso, restarts=0).success:
                continue
            cost = float(np.abs(r_pre.q - q).max())
            if best is None or cost < best[0]:
                best = (cost, G, r_pre.q)
        if best is None:
            raise PlanningError(
                f"the {side} arm cannot grasp the drawer handle at {np.round(handle[:3, 3], 3).tolist()} "
                "(m, base_link) from above; move the cabinet into the workspace or use the other arm"
            )
        return best[1], best[2]


__all__ = ["DrawerExpert"]
