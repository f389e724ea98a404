"""A scripted expert for LIBERO's pick-and-place tasks (run in .venv/libero): it reads the goal from
the task's BDDL (`(In obj region)` / `(On obj target)`), the objects' poses and collision
geometry from the sim, and moves through the same 7-D OSC_POSE actions a policy sends. It
validates the harness (`eval libero --policy expert`) and records the demos the model trains on.

Stages (each a subtask of the recording): approach above the object, descend, close, lift, carry
over the target, lower, release, retreat. The grasp is top-down, the fingers closing across the
object's narrow horizontal axis (principal axes of its collision geometry); a bowl is taken by its
rim. Targets are re-read from the sim when a stage starts; within a stage a P law on the
end-effector position and orientation error gives the action (robosuite's OSC_POSE: 1 = 5 cm
and 0.5 rad per step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .protocol import ProtocolError

POS_SCALE, ROT_SCALE = 0.05, 0.5  # robosuite OSC_POSE output_max: metres / radians per unit action
GAIN = 0.8  # of the remaining error taken per step (P law)
OPEN, CLOSE = -1.0, 1.0
MAX_GAP = 0.08  # m between the Panda's pads, fully open
GAP_MARGIN = 0.016  # m: the pads this much wider than the object as they come down
HAND_HALF_WIDTH = 0.1  # m: the Panda hand's reach from the grip site along the closing axis
HAND_CLEARANCE = 0.03  # m: its underside above the grip site
FLOOR_CLEARANCE = 0.014  # m: the grip site this high over the object's bottom at least (the fingertips reach below it)
LIFT_CHECK = 0.04  # m the hand rises before the grasp is checked (the object must have risen half of it)
MAX_RETRIES = 2  # grasps re-planned after a miss
ROOM_ENOUGH = 0.06  # m: a rim side with this much room outside it is clear; among clear sides the nearest the robot


@dataclass
class Geometry:
    lo: np.ndarray  # world AABB of the collision geoms
    hi: np.ndarray
    centre_xy: np.ndarray
    minor_xy: np.ndarray  # unit vector of the narrow horizontal axis
    minor_width: float
    major_width: float


def _mj(env: Any) -> tuple[Any, Any]:
    sim = env.env.sim
    return getattr(sim.model, "_model", sim.model), getattr(sim.data, "_data", sim.data)


def object_geometry(env: Any, name: str) -> Geometry:
    """The collision geometry of a BDDL object (its root body and the bodies below it)."""
    e = env.env
    if name not in e.obj_body_id:
        raise ProtocolError(f"the task names {name!r}, which is not an object of this scene")
    m, d = _mj(env)
    root = e.obj_body_id[name]
    bodies = {b for b in range(m.nbody) if b == root or _descends(m, b, root)}
    pts = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] in bodies and (m.geom_contype[g] or m.geom_conaffinity[g]):
            c, h = m.geom_aabb[g][:3], m.geom_aabb[g][3:]
            pts.append((signs * h + c) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
    if not pts:
        raise ProtocolError(f"{name!r} has no collision geometry")
    p = np.concatenate(pts)
    xy = p[:, :2]
    centre = 0.5 * (xy.min(0) + xy.max(0))
    w, v = np.linalg.eigh(np.cov((xy - xy.mean(0)).T))
    minor = v[:, 0] / np.linalg.norm(v[:, 0])
    major = v[:, 1] / np.linalg.norm(v[:, 1])
    proj_minor, proj_major = xy @ minor, xy @ major
    return Geometry(
        p.min(0),
        p.max(0),
        centre,
        minor,
        float(np.ptp(proj_minor)),
        float(np.ptp(proj_major)),
    )


def _descends(m: Any, b: int, root: int) -> bool:
    while b > 0:
        b = int(m.body_parentid[b])
        if b == root:
            return True
    return False


def _goal(env: Any) -> tuple[str, str, str]:
    goal = env.env.parsed_problem["goal_state"]
    if len(goal) != 1 or len(goal[0]) != 3 or goal[0][0].lower() not in ("in", "on"):
        raise ProtocolError(f"the expert does one pick-and-place ((In a b) or (On a b)); this task's goal is {goal}")
    rel, obj, target = goal[0]
    return rel.lower(), obj, target


def _target_name(env: Any, target: str) -> str:
    """A BDDL region such as basket_1_contain_region -> the object it belongs to (basket_1)."""
    e = env.env
    if target in e.obj_body_id:
        return target
    for name in sorted(e.obj_body_id, key=len, reverse=True):
        if target.startswith(name + "_"):
            return name
    raise ProtocolError(f"the goal's target {target!r} is no object of this scene")


def _axis_angle(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix."""
    c = min(max((np.trace(R) - 1.0) / 2.0, -1.0), 1.0)
    angle = float(np.arccos(c))
    if angle < 1e-9:
        return np.zeros(3)
    if np.pi - angle < 1e-6:  # half turn: the axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(R) + 1.0) / 2.0, 0.0))
        k = int(np.argmax(axis))
        axis[np.arange(3) != k] *= np.sign(R[k, np.arange(3) != k] + R[np.arange(3) != k, k])
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * np.sin(angle))
    return w * angle


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class LiberoExpert:
    """`eval libero --policy expert`: one pick-and-place from the BDDL goal, closed loop on the sim."""

    needs_images = False
    STAGES = ("approach", "descend", "close", "lift", "carry", "lower", "release", "retreat")

    def __init__(self, chunk: int = 1) -> None:
        self.chunk = chunk
        self.env: Any = None
        self.stage_log: list[tuple[int, str]] = []  # (policy step, stage started): the demo's subtasks

    # ---- the harness's policy interface
    def reset(self, env: Any) -> None:
        self.env = env
        self.rel, self.obj, self.target = _goal(env)
        self.target_obj = _target_name(env, self.target)
        self.stage, self.t, self.t_stage = 0, 0, 0
        self.stage_log = []
        self._plan: dict[str, Any] = {}
        self._home_xy = self._eef()[0][:2]  # where the hand starts: the robot's side of the table
        self._retries = 0

    def infer(self, element: dict) -> np.ndarray:
        return np.stack([self._act() for _ in range(self.chunk)])

    # ---- internals
    def _eef(self) -> tuple[np.ndarray, np.ndarray]:
        robot = self.env.env.robots[0]
        m, d = _mj(self.env)
        sid = (
            robot.eef_site_id
            if hasattr(robot, "eef_site_id")
            else m.site(robot.gripper.important_sites["grip_site"]).id
        )
        return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()

    def _fingers(self) -> tuple[int, int]:
        m, _ = _mj(self.env)
        names = [m.body(b).name for b in range(m.nbody)]
        left = [i for i, n in enumerate(names) if n.endswith("leftfinger")]
        right = [i for i, n in enumerate(names) if n.endswith("rightfinger")]
        if not left or not right:
            raise ProtocolError("the expert needs the Panda gripper's leftfinger / rightfinger bodies")
        return left[0], right[0]

    def _closing_axis(self) -> np.ndarray:
        """World xy direction between the fingers (they close along it)."""
        _, d = _mj(self.env)
        lf, rf = self._fingers()
        v = d.xpos[lf][:2] - d.xpos[rf][:2]
        n = np.linalg.norm(v)
        return v / n if n > 1e-6 else np.array([0.0, 1.0])

    def _finger_distance(self) -> float:
        _, d = _mj(self.env)
        lf, rf = self._fingers()
        return float(np.linalg.norm(d.xpos[lf] - d.xpos[rf]))

    def _preshape(self) -> float:
        """The gripper action that brings the finger gap to the plan's (robosuite moves the fingers
        at a fixed speed by the action's sign: 0 holds them), so the open fingers pass beside the
        object's neighbours instead of onto them."""
        gap = self._finger_distance() - self._plan["finger_offset"]
        want = self._plan["gap"]
        if gap > want + 0.006:
            return CLOSE
        if gap < want - 0.006:
            return OPEN
        return 0.0

    def _start_stage(self, k: int) -> None:
        self.stage, self.t_stage = k, 0
        self.stage_log.append((self.t, self.STAGES[k]))
        p, R = self._eef()
        plan = self._plan
        if k == 0:
            g = object_geometry(self.env, self.obj)
            # the gripper starts fully open (MAX_GAP between the pads): the offset of the finger bodies'
            # distance (measured once: a re-planned grasp starts with the fingers closed)
            plan.setdefault("finger_offset", self._finger_distance() - MAX_GAP)
            if "bowl" in self.obj:  # a bowl by its rim: one finger inside, one outside, closing along the radius
                rim = 0.5 * g.major_width - 0.012
                u = self._clearest_side(g, rim)
                grasp_xy = g.centre_xy + rim * u
                plan["grasp_z"] = g.hi[2] - 0.012
                plan["gap"] = 0.04
            else:
                grasp_xy = g.centre_xy.copy()
                h = g.hi[2] - g.lo[2]
                plan["grasp_z"] = max(g.hi[2] - 0.035, g.lo[2] + 0.5 * h, g.lo[2] + FLOOR_CLEARANCE)
                u, chord = self._clearest_grasp_axis(g, grasp_xy, plan["grasp_z"])
                plan["gap"] = min(MAX_GAP, chord + GAP_MARGIN)
            # turn the fingers' closing axis onto u (the smaller of the two turns: the gripper is symmetric)
            ax = self._closing_axis()
            a = np.arctan2(u[1], u[0]) - np.arctan2(ax[1], ax[0])
            plan["R"] = _rot_z((a + np.pi / 2) % np.pi - np.pi / 2) @ R
            plan["grasp_xy"] = grasp_xy
            plan["above"] = np.array([*grasp_xy, g.hi[2] + 0.08])
            plan["object_z"] = g.lo[2]
        elif k == 3:
            tg = object_geometry(self.env, self.target_obj)
            og = object_geometry(self.env, self.obj)
            hang = p[2] - og.lo[2]  # how far the object hangs below the gripper
            plan["carry_z"] = max(tg.hi[2] + hang + 0.08, p[2] + 0.1)
            plan["hang"] = hang
        elif k in (4, 5):
            # the object's centre (not the gripper) over the target's: a bowl hangs off its rim grasp
            tg, og = object_geometry(self.env, self.target_obj), object_geometry(self.env, self.obj)
            plan["place_xy"] = tg.centre_xy - (og.centre_xy - p[:2])
        if k == 5:
            above = 0.03 if self.rel == "in" else 0.015
            plan["place_z"] = tg.hi[2] + plan["hang"] + above

    def _neighbours(self, above_z: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """xy footprints (lo, hi) of the other objects whose tops are higher than above_z."""
        out = []
        for name in self.env.env.obj_body_id:
            if name == self.obj:
                continue
            try:
                og = object_geometry(self.env, name)
            except ProtocolError:
                continue
            if og.hi[2] > above_z:
                out.append((og.lo[:2], og.hi[:2]))
        return out

    @staticmethod
    def _room(points: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]]) -> float:
        """Smallest xy distance from the points to the boxes (1 m when there are none)."""
        return min((float(np.linalg.norm(pt - np.clip(pt, lo, hi))) for pt in points for lo, hi in boxes), default=1.0)

    def _clearest_grasp_axis(self, g: Geometry, centre: np.ndarray, grasp_z: float) -> tuple[np.ndarray, float]:
        """The closing axis for a top-down grasp at `centre`: within 30 degrees of the object's
        narrow axis (30 degrees: the pads still meet its long sides), the one that keeps the hand
        (HAND_HALF_WIDTH along the closing axis, its underside HAND_CLEARANCE above the grip site)
        farthest from taller neighbours; the smallest turn among equals. Returns it and the chord."""
        boxes = self._neighbours(grasp_z + HAND_CLEARANCE)
        minor = g.minor_xy
        major = np.array([-minor[1], minor[0]])
        best = (-np.inf, 0.0, minor, g.minor_width)
        for th in np.radians(np.arange(-30, 31, 7.5)):
            u = np.cos(th) * minor + np.sin(th) * major
            c, sn = abs(np.cos(th)), abs(np.sin(th))
            chord = min(g.minor_width / max(c, 1e-9), g.major_width / max(sn, 1e-9))
            if chord + GAP_MARGIN > MAX_GAP + 1e-9:
                continue
            span = np.linspace(0.03, HAND_HALF_WIDTH, 5)
            pts = np.concatenate([centre + np.outer(span, u), centre - np.outer(span, u)])
            room = round(min(self._room(pts, boxes), 0.05), 3)  # beyond 5 cm all are clear: take the smallest turn
            key = (room, -abs(th))
            if key > (best[0], best[1]):
                best = (room, -abs(th), u, chord)
        return best[2], best[3]

    def _clearest_side(self, g: Geometry, rim: float) -> np.ndarray:
        """The radial direction (of 16) whose rim point has the most room outside it (up to
        ROOM_ENOUGH): the outer finger and the hand come down there, clear of the neighbours (other
        objects' footprints). Among sides clear enough, the one nearest the hand's start: the far
        side of a bowl at the back of the table is out of the arm's reach (libero_spatial task 6)."""
        others = self._neighbours(g.lo[2] + 0.005)  # anything standing above the table near the bowl
        best, best_key = np.array([1.0, 0.0]), (-np.inf, -np.inf)
        for th in np.linspace(0.0, 2 * np.pi, 16, endpoint=False):
            u = np.array([np.cos(th), np.sin(th)])
            probe = g.centre_xy + (rim + 0.05) * u  # outside the rim, where the outer finger and hand pass
            room = round(min(self._room(probe[None], others), ROOM_ENOUGH), 3)
            key = (room, -float(np.linalg.norm(g.centre_xy + rim * u - self._home_xy)))
            if key > best_key:
                best, best_key = u, key
        return best

    def _move(self, target: np.ndarray, grip: float) -> tuple[np.ndarray, float]:
        p, R = self._eef()
        err = target - p
        a = np.zeros(7)
        a[:3] = np.clip(GAIN * err / POS_SCALE, -1.0, 1.0)
        rot = _axis_angle(self._plan["R"] @ R.T)
        a[3:6] = np.clip(GAIN * rot / ROT_SCALE, -1.0, 1.0)
        a[6] = grip
        self._rot_err = float(np.linalg.norm(rot))
        return a, float(np.linalg.norm(err))

    def _act(self) -> np.ndarray:
        if not self.stage_log:
            self._start_stage(0)
        plan, s = self._plan, self.stage
        p, _ = self._eef()
        if s == 0:
            a, e = self._move(plan["above"], self._preshape())
            # down only once turned and pre-shaped: a hand still turning sweeps its fingers into the object
            done = (e < 0.01 and a[6] == 0.0 and self._rot_err < 0.05) or self.t_stage > 60
        elif s == 1:
            a, e = self._move(np.array([*plan["grasp_xy"], plan["grasp_z"]]), self._preshape())
            done = e < 0.006 or self.t_stage > 40
        elif s == 2:
            a, _ = self._move(np.array([*plan["grasp_xy"], plan["grasp_z"]]), CLOSE)
            done = self.t_stage >= 10
        elif s == 3:
            a, e = self._move(np.array([p[0], p[1], plan["carry_z"]]), CLOSE)
            a[:2] = 0.0
            done = e < 0.015 or self.t_stage > 50
            if p[2] > plan["grasp_z"] + LIFT_CHECK and self._retries < MAX_RETRIES:
                # the hand rose but the object did not: the grasp missed (a finger pushed the object
                # aside on the way down). Open, and plan the grasp again from where it lies now.
                if object_geometry(self.env, self.obj).lo[2] < plan["object_z"] + 0.5 * LIFT_CHECK:
                    self._retries += 1
                    self.t += 1
                    self._start_stage(0)
                    a[6] = OPEN
                    return a
        elif s == 4:
            a, e = self._move(np.array([*plan["place_xy"], plan["carry_z"]]), CLOSE)
            done = e < 0.012 or self.t_stage > 80
        elif s == 5:
            a, e = self._move(np.array([*plan["place_xy"], plan["place_z"]]), CLOSE)
            done = e < 0.008 or self.t_stage > 40
        elif s == 6:
            a, _ = self._move(np.array([*plan["place_xy"], plan["place_z"]]), OPEN)
            done = self.t_stage >= 10
        else:
            a, _ = self._move(np.array([*plan["place_xy"], plan["place_z"] + 0.1]), OPEN)
            done = False
        self.t += 1
        self.t_stage += 1
        if done and s + 1 < len(self.STAGES):
            self._start_stage(s + 1)
        return a
