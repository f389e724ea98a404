"""hang_cup (issue 27): hang a mug by its handle on a mug tree's peg, like the paper's "hang the cup".

The mug stands on the table with its handle pointing to the arm's outer side (within +-0.6 rad);
the mug tree stands beside it, its peg pointing back towards the robot (within +-0.25 rad). The
expert (HangExpert) grasps the mug from above across its body, fingers square to the handle and the
pinch axis through its centre of mass, lifts it, brings the handle's hole in line with the peg
4.5 cm beyond its tip (from 10 cm above), threads it along the peg, lowers it until the handle's top
bar rests on the peg, lets go, rises and waits for the mug to stop swinging.

In target: the peg's axis, between its root and its tip, passes through the handle's hole (in the
mug's frame, where the axis crosses the handle's mid-plane lies inside the hole): a mug leaning on
the peg by its rim, or resting on the tree's base, is not hung. Success also needs the robot to
have let go and the mug at rest for the dwell (sim/success.py), so a mug still swinging is not yet
a success.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

import mujoco
import numpy as np

from atomvla_core.robot import Side
from atomvla_core.robot.spec import GRIPPER_CLOSED, GRIPPER_OPEN, gripper_index

from .expert import ExpertConfig, ExpertPlan, PickPlaceExpert, PlanningError, _pose
from .layout import ObjectSpec, TaskLayout, far_enough
from .scene import SceneIndex, mug_centre_of_mass, mug_handle_hole, mug_tree_peg
from .task_base import Task, pose_matrix

MUG = ObjectSpec(
    name="mug",
    kind="mug",
    description="mug",
    size=(0.03, 0.085, 0.005, 0.022, 0.05),  # 6 cm wide, 8.5 cm tall; a 2.2 x 5 cm handle hole
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.2, 0.45, 0.75, 1.0),
    mass=0.15,
)
MUG_TREE = ObjectSpec(
    name="mug_tree",
    kind="mug_tree",
    description="mug tree",
    size=(0.09, 0.125, 0.006, 0.12),  # a 9 cm peg 12.5 cm above the table, tilted up 7 deg
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.45, 0.5, 0.15, 1.0),  # olive: >= 0.2 (RGB) from every distractor and task object's colour
    mass=1.0,
)


def peg_pose(tree_pose: np.ndarray, spec: ObjectSpec) -> np.ndarray:
    """4x4 world pose of the peg: origin at its root (where it leaves the post), x along its axis
    towards the tip, z as upright as the tilt allows."""
    root, tip = mug_tree_peg(spec)
    R = tree_pose[:3, :3]
    x = R @ (tip - root)
    x /= np.linalg.norm(x)
    y = np.cross([0.0, 0.0, 1.0], x)
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, np.cross(x, y)
    T[:3, 3] = R @ root + tree_pose[:3, 3]
    return T


@dataclass(frozen=True)
class HangConfig:
    """Where the expert puts the mug on the peg (metres along the peg from its root)."""

    hang_at: float = 0.045  # the handle's centre this far out: the mug's body 1.5 cm clear of the post
    start_beyond_tip: float = 0.045  # the threading starts with the hole's centre this far past the tip
    # the move ends this far above the threading start, a vertical line follows: a joint-space move
    # to 6 cm above swept the mug's bottom into the peg's tip
    above_start: float = 0.10
    rest_gap: float = 0.004  # lowered until the handle's top bar is this far above the peg
    wait_s: float = 2.0  # the plan ends holding still this long after the retreat


class HangExpert(PickPlaceExpert):
    """Plans hang_cup (see the module docstring). `plan(q, side, mug_T, peg_T)`: mug_T the mug's
    pose (origin on its inner bottom, handle along x), peg_T from peg_pose().
    Phases: approach, descend, close, lift, move, lower, thread, drop, open, retreat, wait.
    Subtasks: "Pick up the mug" (approach..lift), "Place the mug on the mug tree" (the rest)."""

    def __init__(
        self, kinematics=None, config: ExpertConfig | None = None, mug: ObjectSpec = MUG, tree: ObjectSpec = MUG_TREE
    ):
        super().__init__(kinematics, config or ExpertConfig())
        self.mug, self.tree, self.hang = mug, tree, HangConfig()
        # the pinch axis (the fingers close along the mug's y) through the centre of mass: gravity
        # and the arm's accelerations then put no torque about it, which the pads' torsional
        # friction alone could not resist (a grasp 2.5 cm above it let the mug swing 30 deg)
        self.grasp_offset = mug_centre_of_mass(mug)

    def plan(
        self,
        q_now: np.ndarray,
        side: Side,
        mug_pose: np.ndarray,
        peg: np.ndarray,
        torso: Sequence[float] | None = None,
    ) -> ExpertPlan:
        cfg, hc = self.cfg, self.hang
        q_start = self._start(q_now, side)
        mug_T, peg_T = _pose(mug_pose, "mug_pose"), _pose(peg, "peg_pose")
        up = np.array([0.0, 0.0, 1.0])
        aim = mug_T.copy()
        aim[:3, 3] += mug_T[:3, :3] @ self.grasp_offset
        grasp_T, q_pre, _ = self._choose_grasp(q_start, side, aim, torso)
        gi = gripper_index(side)

        segs: list[tuple[str, np.ndarray]] = []
        q = q_start.copy()
        q_pre[gi] = GRIPPER_OPEN
        segs.append(("approach", self._joint_segment(q, q_pre)))
        descend, q = self._line(q_pre, side, grasp_T, -cfg.pregrasp_height * up, torso, "descend to the mug")
        segs.append(("descend", descend))
        segs.append(("close", self._gripper_segment(q, gi, GRIPPER_CLOSED)))
        q = segs[-1][1][-1].copy()
        G_start, q_above = self._threading_start(q, side, mug_T, grasp_T, peg_T, torso)
        # lift to the height the move ends at (at least lift_height): the move is then level, and
        # the mug's bottom passes above the peg (on a raised mug tree a 15 cm lift swept it into it)
        lift_by = max(cfg.lift_height, G_start[2, 3] + hc.above_start - grasp_T[2, 3])
        lift, q = self._line(q, side, grasp_T, lift_by * up, torso, "lift the mug", start_offset=np.zeros(3))
        segs.append(("lift", lift))
        pick_end = sum(len(f) for _, f in segs) - 1
        q_above[gi] = q[gi]
        segs.append(("move", self._joint_segment(q, q_above)))
        q = q_above
        lower, q = self._line(
            q, side, G_start, -hc.above_start * up, torso, "lower the mug to the peg", start_offset=hc.above_start * up
        )
        segs.append(("lower", lower))
        hole_z = mug_handle_hole(self.mug)[1]
        rest_drop = (hole_z[1] - hole_z[0]) / 2 - self.tree.size[2] - hc.rest_gap
        peg_dir = peg_T[:3, 0]
        start_pt = peg_T[:3, 3] + (self.tree.size[0] + hc.start_beyond_tip) * peg_dir
        hang_pt = peg_T[:3, 3] + hc.hang_at * peg_dir
        thread_vec = hang_pt - start_pt
        thread_vec[2] = 0.0  # horizontal: the tilt raises the peg by < 1 cm along the way, in a 5 cm hole
        thread, q = self._line(
            q, side, G_start, thread_vec, torso, "thread the handle onto the peg", start_offset=np.zeros(3)
        )
        segs.append(("thread", thread))
        G_hang = G_start.copy()
        G_hang[:3, 3] += thread_vec
        rest = np.array([0.0, 0.0, -rest_drop + (hang_pt - start_pt)[2]])
        drop, q = self._line(q, side, G_hang, rest, torso, "rest the handle on the peg", start_offset=np.zeros(3))
        segs.append(("drop", drop))
        G_rest = G_hang.copy()
        G_rest[:3, 3] += rest
        segs.append(("open", self._gripper_segment(q, gi, GRIPPER_OPEN)))
        q = segs[-1][1][-1].copy()
        # straight up; less high where a raised mug tree puts the full retreat out of reach (the
        # fingers are beside the mug, not over it: any rise lets it swing free)
        for rise in (cfg.retreat_height, 0.07, 0.04):
            try:
                retreat, q_end = self._line(q, side, G_rest, rise * up, torso, "retreat", start_offset=np.zeros(3))
                break
            except PlanningError:
                if rise == 0.04:
                    raise
        q = q_end
        segs.append(("retreat", retreat))
        # hold still while the released mug swings to rest on the peg (about a second): the
        # dwelled success check needs it at rest, and a policy should learn to wait, not to reach
        segs.append(("wait", np.repeat(q[None], self._n_frames(hc.wait_s), axis=0)))
        labels = (
            (f"Pick up the {cfg.object_name}", pick_end),
            # method.md's vocabulary has no "Hang": hanging is its "Place the <object> on the <target>"
            (f"Place the {cfg.object_name} on the {cfg.target_name}", None),
        )
        return self.assemble(q_start, side, segs, labels, grasp_T, G_rest)

    def _threading_start(
        self, q: np.ndarray, side: Side, mug_T: np.ndarray, grasp_T: np.ndarray, peg_T: np.ndarray, torso
    ) -> tuple[np.ndarray, np.ndarray]:
        """The gripper pose that puts the handle's hole on the peg's axis start_beyond_tip past its
        tip, for each of the mug's two ways round (handle to either side of the peg), and the arm
        pose above_start above it: the reachable one that turns the gripper least from its grasp."""
        cfg, hc = self.cfg, self.hang
        up = np.array([0.0, 0.0, 1.0])
        hole_x, hole_z = mug_handle_hole(self.mug)
        hole_c = np.array([np.mean(hole_x), 0.0, np.mean(hole_z)])
        grip_in_mug = np.linalg.inv(mug_T) @ grasp_T
        peg_dir = peg_T[:3, 0]
        flat = np.array([peg_dir[0], peg_dir[1], 0.0]) / np.hypot(peg_dir[0], peg_dir[1])
        start_pt = peg_T[:3, 3] + (self.tree.size[0] + hc.start_beyond_tip) * peg_dir
        best = None
        for sign in (1.0, -1.0):
            # mug y (the hole's axis) along the peg's horizontal direction, mug z up
            my = sign * flat
            mx = np.cross(my, up)
            M = np.eye(4)
            M[:3, 0], M[:3, 1], M[:3, 2] = mx, my, up
            M[:3, 3] = start_pt - M[:3, :3] @ hole_c
            G_start = M @ grip_in_mug
            above = G_start.copy()
            above[2, 3] += hc.above_start
            r = self.kin.ik(side, above, q, torso=torso, restarts=cfg.ik_restarts)
            if not r.success:
                continue
            # a top-down gripper's heading is where its z axis points (its x points down)
            heading_change = abs(
                math.remainder(
                    math.atan2(G_start[1, 2], G_start[0, 2]) - math.atan2(grasp_T[1, 2], grasp_T[0, 2]), 2 * math.pi
                )
            )
            if best is None or heading_change < best[0]:
                best = (heading_change, G_start, r.q)
        if best is None:
            raise PlanningError(
                f"the {side} arm cannot bring the mug's handle to the peg at {np.round(start_pt, 3).tolist()} "
                "(m, base_link); move the mug tree into the workspace or use the other arm"
            )
        return best[1], best[2]


@dataclass(frozen=True)
class HangCupTask(Task):
    """See the module docstring."""

    mug: ObjectSpec = MUG
    tree: ObjectSpec = MUG_TREE
    tree_x: tuple[float, float] = (0.56, 0.62)
    tree_y: tuple[float, float] = (0.10, 0.26)  # the left arm's; mirrored for the right
    tree_yaw: tuple[float, float] = (-0.25, 0.25)
    handle_spread: float = 0.6  # the mug's handle within this of pointing to the arm's outer side
    min_gap: float = 0.04

    def __post_init__(self) -> None:
        object.__setattr__(self, "moved_object", self.mug.name)
        object.__setattr__(self, "target_object", self.tree.name)

    @property
    def prototypes(self) -> tuple[ObjectSpec, ...]:
        return (self.mug, self.tree)

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        side: Side = self.arm if self.arm != "auto" else ("left" if rng.uniform() < 0.5 else "right")
        sy = 1.0 if side == "left" else -1.0
        top = self.workspace.table.height
        tree = replace(
            self.tree.moved_to((rng.uniform(*self.tree_x), sy * rng.uniform(*self.tree_y)), top),
            yaw=float(rng.uniform(*self.tree_yaw)),
        )
        region = self.workspace.region(side)
        for _ in range(500):
            xy = region.sample(rng)
            if far_enough(xy, self.mug.footprint_radius, [(tree.xy, tree.footprint_radius)], self.min_gap):
                break
        else:
            raise RuntimeError(f"{self.name}: no spot for the mug {self.min_gap} m clear of the mug tree")
        yaw = sy * math.pi / 2 + float(rng.uniform(-self.handle_spread, self.handle_spread))
        mug = replace(self.mug.moved_to(xy, top), yaw=yaw)
        return TaskLayout(self.name, seed, "none", side, self.instruction, (mug, tree), self.workspace)

    def threaded(self, data: mujoco.MjData, index: SceneIndex) -> tuple[bool, float]:
        """(the peg passes through the handle's hole, how far (m) the peg's axis crosses the
        handle's mid-plane from the hole's centre)."""
        lay = index.layout
        mb, tb = index.body[self.mug.name], index.body[self.tree.name]
        Rm, pm = data.xmat[mb].reshape(3, 3), data.xpos[mb]
        Rt, pt = data.xmat[tb].reshape(3, 3), data.xpos[tb]
        root, tip = mug_tree_peg(lay.object(self.tree.name))
        a, b = Rm.T @ (Rt @ root + pt - pm), Rm.T @ (Rt @ tip + pt - pm)  # in the mug's frame
        (x0, x1), (z0, z1) = mug_handle_hole(lay.object(self.mug.name))
        centre = np.array([(x0 + x1) / 2, (z0 + z1) / 2])
        if abs(b[1] - a[1]) < 1e-9:  # the peg lies in the handle's plane: not through it
            return False, float("inf")
        lam = -a[1] / (b[1] - a[1])
        cross = a + lam * (b - a)
        dist = float(np.linalg.norm(cross[[0, 2]] - centre))
        inside = 0.0 <= lam <= 1.0 and x0 < cross[0] < x1 and z0 < cross[2] < z1
        return bool(inside), dist

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        return self.threaded(data, index)[0]

    def describe_failure(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> str:
        ok, dist = self.threaded(data, index)
        where = np.round(data.xpos[index.body[self.mug.name]], 3).tolist()
        if ok:
            return f"the mug hangs on the peg but is still moving or held (position {where})"
        return f"the mug is not on the peg (final position {where}; the peg passes {dist * 100:.1f} cm from its handle's hole)"

    def expert_poses(self, poses: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(mug pose, peg pose) for HangExpert.plan, from SimRobot.object_poses()."""
        return pose_matrix(poses[self.mug.name]), peg_pose(pose_matrix(poses[self.tree.name]), self.tree)

    def make_expert(self, kin=None, rate_hz: float = 15.0):
        cfg = ExpertConfig(
            rate_hz=rate_hz,
            object_name=self.mug.description,
            target_name=self.tree.description,
            pitches=(math.pi / 2,),
            yaw_offsets=(0.0, math.pi),  # fingers square to the handle, either way round
            nominal_heading=None,
        )
        return HangExpert(kin, cfg, self.mug, self.tree)
