"""Scripted pick-and-place expert for the R1 Lite: joint-target trajectories from IK, no ROS, no sim.

Usage::

    from atomvla_core.sim.expert import PickPlaceExpert
    expert = PickPlaceExpert()                          # R1LiteKinematics + load_joint_limits()
    plan = expert.plan(q_now, "left", cube_T, bowl_T)   # 4x4 poses in base_link (= world)
    for i, q14 in enumerate(plan.targets):              # send one 14-D target per frame
        sim.step(q14)                                   # plan.dt = 1 / rate_hz apart
    plan.subtasks  # (Subtask("Pick up the red cube", 0, k), Subtask("Place ...", k + 1, T - 1))

Inputs:
  q_now        the robot's current 14-D joint state (JOINT_NAMES order; gripper 0..100).
  side         "left" or "right": the arm that does the task; the other arm holds q_now.
  object_pose  4x4 pose of the object; its origin is the grasp point (a cube's centre). The
               grasp is top-down (or tilted down, see ExpertConfig.pitches) with the fingers
               closing across two faces: the gripper yaw is the object's yaw modulo 90 deg.
  target_pose  4x4 pose of the place target (a bowl): origin = where the object should come to
               rest (the bowl's inner bottom centre). The object is released with its origin
               `release_height` above it.
  torso        the torso values (default TORSO_DEFAULT), as held by the sim.

Output (ExpertPlan): `targets` (T, 14) joint targets, targets[i] to be commanded at frame i
(time i * dt from the start; targets[0] is a small step from q_now); `phases` (name, first and
last frame, inclusive) for approach, descend, close, lift, move, lower, open, retreat;
`subtasks` as atomvla_core.subtasks.schema.Subtask (inclusive frame ranges, contiguous, covering
the plan): "Pick up the <object>" = approach..lift, "Place the <object> into the <target>" =
move..retreat.

Motion: each phase is a minimum-jerk segment (zero velocity and acceleration at both ends).
Large moves (approach, move) interpolate in joint space between IK solutions (the hand may sag
~1 cm below the lower end point on the way; the 15 cm lift and 10 cm clearance cover it); descend, lift,
lower and retreat follow straight vertical lines of the grasp centre (IK each frame, seeded from
the previous frame). Segment durations are stretched until every joint stays within
`speed_fraction` of the velocity and acceleration limits of load_joint_limits(), and all targets
stay inside the position limits. A target the arm cannot reach raises PlanningError.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from atomvla_core.robot.kinematics import GRASP_FRAMES, R1LiteKinematics, grasp_pose
from atomvla_core.robot.spec import (
    ACTION_DIM,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    SIDES,
    JointLimits,
    Side,
    arm_slice,
    gripper_index,
    load_joint_limits,
)
from atomvla_core.subtasks.schema import Subtask

PHASES = ("approach", "descend", "close", "lift", "move", "lower", "open", "retreat")
PICK_PHASES = PHASES[:4]
PLACE_PHASES = PHASES[4:]


class PlanningError(ValueError):
    """The expert cannot produce a plan (unreachable pose, bad input); the message says which."""


@dataclass(frozen=True)
class ExpertConfig:
    """Parameters of the scripted pick-and-place (metres, seconds, rad)."""

    rate_hz: float = 15.0
    pregrasp_height: float = 0.12  # approach ends this far above the grasp point
    lift_height: float = 0.15  # lift the object this far above the grasp point
    transport_clearance: float = 0.10  # above-target height over the release point
    release_height: float = 0.05  # object origin above the target origin at release
    release_opening: float = GRIPPER_OPEN  # gripper value the release opens to (less in a narrow container)
    retreat_height: float = 0.10
    descend_speed: float = 0.08  # m/s on average along the vertical segments (peak 1.875x)
    gripper_time: float = 1.0  # s for a full close/open (limits allow ~0.7 s)
    settle_time: float = 0.3  # s of hold after closing / opening
    speed_fraction: float = 0.5  # of the joint velocity and acceleration limits
    min_segment_time: float = 0.6  # s, for joint-space segments
    pitches: tuple[float, ...] = (np.pi / 2, 1.35, 1.15)  # approach tilt candidates, down first
    yaw_offsets: tuple[float, ...] = (0.0, np.pi / 2, -np.pi / 2, np.pi)  # cube symmetry
    ik_restarts: int = 10  # random restarts per candidate grasp / place pose
    # Grasp heading (base_link yaw of the gripper) preferred among the cube's four symmetric ones:
    # the reachable candidate nearest to it wins, so the heading, and with it the wrist joints, is a
    # continuous function of the cube's yaw (one jump, at nominal +- 45 deg) that a policy can learn.
    # None: the candidate whose pre-grasp is nearest the current arm pose (jumps wherever two tie).
    nominal_heading: float | None = 0.0
    object_name: str = "red cube"
    target_name: str = "bowl"

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class PhaseSpan:
    name: str
    start_frame: int
    end_frame: int  # inclusive


@dataclass(frozen=True)
class ExpertPlan:
    """A time-parameterised pick-and-place: see the module docstring."""

    side: Side
    dt: float
    targets: np.ndarray  # (T, 14)
    phases: tuple[PhaseSpan, ...]
    subtasks: tuple[Subtask, ...]
    grasp_pose: np.ndarray  # 4x4, the grasp frame at the object
    release_pose: np.ndarray  # 4x4, the grasp frame at release
    grasp_frame: int = field(default=0)  # first frame with the gripper closing (end of descend + 1)

    def __len__(self) -> int:
        return len(self.targets)

    @property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.phases)

    def phase(self, name: str) -> PhaseSpan:
        for p in self.phases:
            if p.name == name:
                return p
        raise KeyError(f"no phase {name!r}; phases: {[p.name for p in self.phases]}")

    def phase_at(self, frame: int) -> str:
        for p in self.phases:
            if p.start_frame <= frame <= p.end_frame:
                return p.name
        raise IndexError(f"frame {frame} outside the plan (0..{len(self) - 1})")


def _min_jerk(n: int) -> np.ndarray:
    """n samples of the minimum-jerk profile over (0, 1], ending at 1."""
    tau = np.arange(1, n + 1) / n
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise PlanningError(f"{what} must be a finite 4x4 homogeneous transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise PlanningError(f"{what}: the rotation part is not orthonormal")
    return T


class PickPlaceExpert:
    """Plans pick-and-place joint trajectories with R1LiteKinematics (see the module docstring)."""

    def __init__(
        self,
        kinematics: R1LiteKinematics | None = None,
        config: ExpertConfig = ExpertConfig(),
        limits: JointLimits | None = None,
    ) -> None:
        self.kin = kinematics or R1LiteKinematics()
        self.cfg = config
        self.limits = limits or load_joint_limits()

    # ------------------------------------------------------------------ public
    def plan(
        self,
        q_now: np.ndarray,
        side: Side,
        object_pose: np.ndarray,
        target_pose: np.ndarray,
        torso: Sequence[float] | None = None,
    ) -> ExpertPlan:
        cfg = self.cfg
        q_start = self._start(q_now, side)
        segs, _, grasp_T, release_T = self.pick_place_segments(
            q_start, side, _pose(object_pose, "object_pose"), _pose(target_pose, "target_pose"), torso
        )
        pick_end = sum(len(f) for name, f in segs[: PHASES.index("lift") + 1]) - 1
        labels = (
            (f"Pick up the {cfg.object_name}", pick_end),
            (f"Place the {cfg.object_name} into the {cfg.target_name}", None),
        )
        return self.assemble(q_start, side, segs, labels, grasp_T, release_T)

    def pick_place_segments(
        self, q_start: np.ndarray, side: Side, obj: np.ndarray, tgt: np.ndarray, torso
    ) -> tuple[list[tuple[str, np.ndarray]], np.ndarray, np.ndarray, np.ndarray]:
        """The eight phases from `q_start`: (segments, last q, grasp pose, release pose)."""
        cfg = self.cfg
        grasp_T, q_pre, q_grasp = self._choose_grasp(q_start, side, obj, torso)
        up = np.array([0.0, 0.0, 1.0])
        gi = gripper_index(side)

        segs: list[tuple[str, np.ndarray]] = []
        q = q_start.copy()
        q_pre[gi] = GRIPPER_OPEN
        segs.append(("approach", self._joint_segment(q, q_pre)))
        q = q_pre
        descend, q = self._line(q, side, grasp_T, -cfg.pregrasp_height * up, torso, "descend to the object")
        segs.append(("descend", descend))
        segs.append(("close", self._gripper_segment(q, gi, GRIPPER_CLOSED)))
        q = segs[-1][1][-1].copy()
        lift, q = self._line(q, side, grasp_T, cfg.lift_height * up, torso, "lift the object", start_offset=np.zeros(3))
        segs.append(("lift", lift))

        # place: keep the grasp orientation if possible (the object hangs the same way)
        release_pos = tgt[:3, 3] + (cfg.release_height + (grasp_T[:3, 3] - obj[:3, 3]) @ up) * up
        above = release_pos + cfg.transport_clearance * up
        q_above, release_T = self._place_solution(q, side, grasp_T, above, torso)
        segs.append(("move", self._joint_segment(q, q_above)))
        q = q_above
        lower, q = self._line(
            q,
            side,
            release_T,
            -cfg.transport_clearance * up,
            torso,
            "lower into the target",
            start_offset=cfg.transport_clearance * up,
        )
        segs.append(("lower", lower))
        segs.append(("open", self._gripper_segment(q, gi, cfg.release_opening)))
        q = segs[-1][1][-1].copy()
        retreat, q = self._line(q, side, release_T, cfg.retreat_height * up, torso, "retreat", start_offset=np.zeros(3))
        segs.append(("retreat", retreat))
        return segs, q, grasp_T, release_T

    def _start(self, q_now: np.ndarray, side: Side) -> np.ndarray:
        if side not in SIDES:
            raise PlanningError(f"side must be 'left' or 'right', got {side!r}")
        q_now = np.asarray(q_now, dtype=float)
        if q_now.shape != (ACTION_DIM,) or not np.all(np.isfinite(q_now)):
            raise PlanningError(
                f"q_now must be a finite 14-D joint vector (JOINT_NAMES order), got shape {q_now.shape}"
            )
        return self.limits.clip(q_now)  # a state a hair outside the limits must not poison the plan

    def assemble(
        self,
        q_start: np.ndarray,
        side: Side,
        segs: list[tuple[str, np.ndarray]],
        labels: Sequence[tuple[str, int | None]],
        grasp_T: np.ndarray,
        release_T: np.ndarray,
    ) -> ExpertPlan:
        """Segments -> ExpertPlan. `labels`: (subtask instruction, its last frame), in order, the last
        one's frame None (it runs to the end of the plan)."""
        targets = np.concatenate([s for _, s in segs])
        # the other arm and its gripper hold their current values throughout
        other = "right" if side == "left" else "left"
        targets[:, arm_slice(other)] = q_start[arm_slice(other)]
        targets[:, gripper_index(other)] = q_start[gripper_index(other)]
        targets = self.limits.clip(targets)
        phases, start = [], 0
        for name, s in segs:
            phases.append(PhaseSpan(name, start, start + len(s) - 1))
            start += len(s)
        subtasks, first = [], 0
        for text, last in labels:
            end = len(targets) - 1 if last is None else last
            subtasks.append(Subtask(text, first, end))
            first = end + 1
        targets.setflags(write=False)
        closes = [p for p in phases if p.name == "close"]
        return ExpertPlan(
            side=side,
            dt=self.cfg.dt,
            targets=targets,
            phases=tuple(phases),
            subtasks=tuple(subtasks),
            grasp_pose=grasp_T,
            release_pose=release_T,
            grasp_frame=closes[0].start_frame if closes else 0,
        )

    # ------------------------------------------------------------------ grasp / place choice
    def _choose_grasp(
        self, q: np.ndarray, side: Side, obj: np.ndarray, torso
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pick the reachable grasp orientation with the heading nearest cfg.nominal_heading (or, when
        that is None, the one whose pre-grasp is closest to the current arm pose)."""
        cfg = self.cfg
        obj_yaw = float(np.arctan2(obj[1, 0], obj[0, 0]))
        best = None
        sl = arm_slice(side)
        bearing = float(np.arctan2(obj[1, 3], obj[0, 3]))  # of the object, seen from the robot
        for pitch in cfg.pitches:
            for off in cfg.yaw_offsets:
                # heading = the object's yaw (+ k * 90 deg): the finger axis is then normal to two of
                # its faces. Tilted approaches must point away from the robot.
                heading = (obj_yaw + off + np.pi) % (2 * np.pi) - np.pi
                tilted = pitch < np.pi / 2 - 1e-6
                if tilted and abs((heading - bearing + np.pi) % (2 * np.pi) - np.pi) > np.pi / 2:
                    continue
                G = grasp_pose(obj[:3, 3], pitch, heading)
                pre = G.copy()
                pre[2, 3] += cfg.pregrasp_height
                r_pre = self.kin.ik(side, pre, q, torso=torso, restarts=cfg.ik_restarts)
                if not r_pre.success:
                    continue
                r_g = self.kin.ik(side, G, r_pre.q, torso=torso, restarts=0)
                lifted = G.copy()
                lifted[2, 3] += cfg.lift_height
                r_l = self.kin.ik(side, lifted, r_pre.q, torso=torso, restarts=0)
                if not (r_g.success and r_l.success):
                    continue
                if cfg.nominal_heading is None:
                    cost = float(np.abs(r_pre.q[sl] - q[sl]).max())
                else:
                    cost = abs((heading - cfg.nominal_heading + np.pi) % (2 * np.pi) - np.pi)
                if best is None or cost < best[0]:
                    best = (cost, G, r_pre.q, r_g.q)
            if best is not None:
                break  # prefer the steepest reachable pitch
        if best is None:
            raise PlanningError(
                f"the {side} arm cannot grasp the object at {np.round(obj[:3, 3], 3).tolist()} (m, base_link) "
                f"from above with any of the pitches {cfg.pitches}; move the object into the workspace "
                "(see robot_description/README.md) or use the other arm"
            )
        return best[1], best[2], best[3]

    def _place_solution(
        self, q: np.ndarray, side: Side, grasp_T: np.ndarray, above: np.ndarray, torso
    ) -> tuple[np.ndarray, np.ndarray]:
        """IK above the target keeping the grasp orientation, else the grasp rotated about z."""
        for off in (0.0, np.pi / 2, -np.pi / 2, np.pi):
            c, s = np.cos(off), np.sin(off)
            Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            T = np.eye(4)
            T[:3, :3] = Rz @ grasp_T[:3, :3]
            T[:3, 3] = above
            r = self.kin.ik(side, T, q, torso=torso, restarts=self.cfg.ik_restarts)
            if not r.success:
                continue
            down = T.copy()
            down[2, 3] -= self.cfg.transport_clearance
            if self.kin.ik(side, down, r.q, torso=torso, restarts=0).success:
                release = T.copy()
                release[2, 3] -= self.cfg.transport_clearance
                qa = r.q.copy()
                qa[gripper_index(side)] = q[gripper_index(side)]
                return qa, release
        raise PlanningError(
            f"the {side} arm cannot reach above the target at {np.round(above, 3).tolist()} (m, base_link) "
            "with the object held; move the target into the workspace or use the other arm"
        )

    # ------------------------------------------------------------------ segments
    def _n_frames(self, duration: float) -> int:
        return max(1, int(np.ceil(duration * self.cfg.rate_hz - 1e-9)))

    def _joint_segment(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Minimum-jerk joint interpolation q0 -> q1 within the velocity/acceleration budget."""
        cfg, lim = self.cfg, self.limits
        delta = np.abs(q1 - q0)
        v, a = cfg.speed_fraction * lim.max_velocity, cfg.speed_fraction * lim.max_acceleration
        # min-jerk peaks: velocity 1.875 d/T, acceleration 5.774 d/T^2
        T = max(cfg.min_segment_time, float(np.max(1.875 * delta / v)), float(np.sqrt(np.max(5.774 * delta / a))))
        s = _min_jerk(self._n_frames(T))
        return q0 + s[:, None] * (q1 - q0)

    def _gripper_segment(self, q: np.ndarray, gi: int, value: float) -> np.ndarray:
        cfg = self.cfg
        n_move = self._n_frames(cfg.gripper_time * abs(value - q[gi]) / 100.0)
        n_hold = self._n_frames(cfg.settle_time)
        seg = np.repeat(q[None], n_move + n_hold, axis=0)
        seg[:n_move, gi] = q[gi] + (value - q[gi]) * np.linspace(0, 1, n_move + 1)[1:]
        seg[n_move:, gi] = value
        return seg

    def _line(
        self,
        q: np.ndarray,
        side: Side,
        T_ref: np.ndarray,
        offset: np.ndarray,
        torso,
        what: str,
        start_offset: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Straight line of the grasp centre from T_ref + start_offset to T_ref + start_offset + offset.

        start_offset defaults to -offset (the line ends at T_ref). Returns (frames, last q).
        """
        cfg, lim = self.cfg, self.limits
        start = -offset if start_offset is None else start_offset
        dist = float(np.linalg.norm(offset))
        duration = max(cfg.min_segment_time, dist / cfg.descend_speed)
        sl = arm_slice(side)
        vmax = cfg.speed_fraction * lim.max_velocity[sl] * cfg.dt
        for _ in range(6):  # stretch until joint steps fit the velocity budget
            frames, qi, ok = [], q.copy(), True
            for s in _min_jerk(self._n_frames(duration)):
                T = T_ref.copy()
                T[:3, 3] = T_ref[:3, 3] + start + s * offset
                r = self.kin.ik(side, T, qi, torso=torso, restarts=0, max_iters=60)
                if not r.success:
                    raise PlanningError(
                        f"{what}: the {side} arm cannot follow the straight line at "
                        f"{np.round(T[:3, 3], 3).tolist()} (IK error {r.pos_err * 1e3:.1f} mm)"
                    )
                if np.any(np.abs(r.q[sl] - qi[sl]) > vmax):
                    ok = False
                qi = r.q
                frames.append(qi.copy())
            if ok:
                return np.asarray(frames), qi
            duration *= 1.5
        raise PlanningError(f"{what}: the straight line needs joint speeds above the limits (near a singularity)")


def grasp_frame_name(side: Side) -> str:
    """The kinematic frame the expert positions (the grasp centre between the pads)."""
    return GRASP_FRAMES[side]
