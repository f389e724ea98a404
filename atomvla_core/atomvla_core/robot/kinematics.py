"""Pinocchio kinematics of the R1 Lite: FK, frame Jacobians and damped least-squares IK per arm.

The model is built from robot_description/urdf/r1lite.urdf (pinocchio.buildModelFromUrdf) and
reduced to the 15 joints that move the end effectors and cameras: torso_joint1..3 and the twelve
arm joints. The chassis (steer/wheel) and finger joints are locked at 0; neither moves any frame
this module exposes.

Inputs are the policy's 14-D joint vector (JOINT_NAMES order: arm rad, gripper 0..100 - the
gripper entries are ignored) plus the three torso values (default TORSO_DEFAULT).

Frames (names accepted by `pose`, `jacobian`, `ik`):
  left_gripper_link, right_gripper_link     flange frames of the grippers (x = approach axis)
  left_grasp, right_grasp                   grasp centre between the finger pads
  camera_head_left_link, left_D405_link, right_D405_link   camera optical frames (z forward,
                                            x right, y down: ROS optical convention)

Conventions: poses are 4x4 homogeneous matrices in the base_link (= world) frame. Jacobians are
6 x 17 with rows [linear xyz; angular xyz], both expressed in base_link axes at the frame's origin
(pinocchio LOCAL_WORLD_ALIGNED), and columns KIN_JOINT_NAMES = JOINT_NAMES + TORSO_JOINT_NAMES
(the gripper columns are zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .spec import ACTION_DIM, JOINT_NAMES, SIDES, Side, arm_joint_names, arm_slice, load_joint_limits
from .torso import TORSO_DEFAULT, TORSO_JOINT_NAMES

KIN_JOINT_NAMES: tuple[str, ...] = JOINT_NAMES + TORSO_JOINT_NAMES

GRIPPER_FRAMES = {s: f"{s}_gripper_link" for s in SIDES}
GRASP_FRAMES = {s: f"{s}_grasp" for s in SIDES}
CAMERA_FRAMES = {
    "head": "camera_head_left_link",
    "wrist_left": "left_D405_link",
    "wrist_right": "right_D405_link",
}
FRAME_NAMES: tuple[str, ...] = (
    GRIPPER_FRAMES["left"],
    GRASP_FRAMES["left"],
    GRIPPER_FRAMES["right"],
    GRASP_FRAMES["right"],
    *CAMERA_FRAMES.values(),
)


@dataclass(frozen=True)
class IKResult:
    """Outcome of `R1LiteKinematics.ik`.

    q: the 14-D joint vector with the solved arm replaced (other entries copied from the seed).
    success: both errors under tolerance. pos_err [m], rot_err [rad]: residual at q.
    """

    q: np.ndarray
    success: bool
    pos_err: float
    rot_err: float
    iterations: int
    restarts: int


def _se3(T: np.ndarray | pin.SE3) -> pin.SE3:
    if isinstance(T, pin.SE3):
        return T
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"expected a 4x4 homogeneous transform, got shape {T.shape}")
    return pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())


class R1LiteKinematics:
    """FK, Jacobians and per-arm DLS IK on the URDF (see the module docstring for conventions)."""

    def __init__(
        self, urdf_path: str | Path | None = None, torso: Sequence[float] | np.ndarray = TORSO_DEFAULT
    ) -> None:
        if urdf_path is None:
            from robot_description import URDF_PATH

            urdf_path = URDF_PATH
        from robot_description.geometry import GRASP_CENTRE_IN_GRIPPER

        full = pin.buildModelFromUrdf(str(urdf_path))
        keep = set(KIN_JOINT_NAMES)
        missing = [n for n in keep - {"left_gripper", "right_gripper"} if not full.existJointName(n)]
        if missing:
            raise ValueError(f"{urdf_path}: URDF lacks joints {sorted(missing)}")
        lock = [full.getJointId(n) for n in full.names[1:] if n not in keep]
        self.model: pin.Model = pin.buildReducedModel(full, lock, pin.neutral(full))
        for side in SIDES:
            gid = self.model.getFrameId(GRIPPER_FRAMES[side])
            g = self.model.frames[gid]
            placement = g.placement * pin.SE3(np.eye(3), np.asarray(GRASP_CENTRE_IN_GRIPPER, float))
            self.model.addFrame(pin.Frame(GRASP_FRAMES[side], g.parentJoint, gid, placement, pin.FrameType.OP_FRAME))
        self.data: pin.Data = self.model.createData()
        self._fid: dict[str, int] = {n: self.model.getFrameId(n) for n in FRAME_NAMES}
        # 14-D + torso index -> pinocchio q index (all kept joints are 1-DoF, so idx_q == idx_v)
        self._kin_to_q = np.full(len(KIN_JOINT_NAMES), -1, dtype=int)
        for i, n in enumerate(KIN_JOINT_NAMES):
            if self.model.existJointName(n):
                self._kin_to_q[i] = self.model.joints[self.model.getJointId(n)].idx_q
        self._valid = self._kin_to_q >= 0
        self._arm14 = np.flatnonzero(self._valid[:ACTION_DIM])
        self._q_arm = self._kin_to_q[self._arm14]
        self._q_torso = self._kin_to_q[ACTION_DIM:]
        if self.model.nq != len(self._arm14) + 3:
            raise ValueError(f"{urdf_path}: reduced model has nq={self.model.nq}, expected 15 (torso + arms)")
        # configuration() builds [torso, left arm, right arm]; permute if the model orders differently
        order = np.concatenate((self._q_torso, self._q_arm))
        perm = np.argsort(order)
        self._perm = None if np.array_equal(order, np.arange(self.model.nq)) else perm
        self._arm_v = {
            s: np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in arm_joint_names(s)]) for s in SIDES
        }
        lim = load_joint_limits()
        self.arm_lower = {s: lim.lower[arm_slice(s)].copy() for s in SIDES}
        self.arm_upper = {s: lim.upper[arm_slice(s)].copy() for s in SIDES}
        self.torso = np.asarray(torso, dtype=float).copy()

    # ------------------------------------------------------------------ configuration
    def configuration(self, q14: np.ndarray, torso: Sequence[float] | None = None) -> np.ndarray:
        """The pinocchio configuration for a 14-D joint vector and torso values."""
        q14 = np.asarray(q14, dtype=float)
        if q14.shape != (ACTION_DIM,):
            raise ValueError(f"expected a 14-D joint vector in JOINT_NAMES order, got shape {q14.shape}")
        if torso is None:
            t = self.torso
        else:
            t = np.asarray(torso, dtype=float)
            if t.shape != (3,):
                raise ValueError(f"expected 3 torso values {TORSO_JOINT_NAMES}, got shape {t.shape}")
        q = np.concatenate((t, q14[0:6], q14[7:13]))  # torso, left arm, right arm
        return q if self._perm is None else q[self._perm]

    def _frame(self, frame: str) -> int:
        try:
            return self._fid[frame]
        except KeyError:
            raise ValueError(f"unknown frame {frame!r}; known frames: {', '.join(FRAME_NAMES)}") from None

    # ------------------------------------------------------------------ FK
    def pose(self, frame: str, q14: np.ndarray, torso: Sequence[float] | None = None) -> np.ndarray:
        """4x4 pose of one frame in base_link."""
        pose: np.ndarray = self.pose_se3(frame, q14, torso).homogeneous
        return pose

    def pose_se3(self, frame: str, q14: np.ndarray, torso: Sequence[float] | None = None) -> pin.SE3:
        fid = self._frame(frame)
        pin.forwardKinematics(self.model, self.data, self.configuration(q14, torso))
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def fk(
        self, q14: np.ndarray, torso: Sequence[float] | None = None, frames: Sequence[str] = FRAME_NAMES
    ) -> dict[str, np.ndarray]:
        """4x4 poses of several frames (default: all of FRAME_NAMES) in base_link."""
        fids = [self._frame(f) for f in frames]
        pin.forwardKinematics(self.model, self.data, self.configuration(q14, torso))
        return {
            f: pin.updateFramePlacement(self.model, self.data, i).homogeneous for f, i in zip(frames, fids, strict=True)
        }

    # ------------------------------------------------------------------ Jacobians
    def jacobian(self, frame: str, q14: np.ndarray, torso: Sequence[float] | None = None) -> np.ndarray:
        """6 x 17 frame Jacobian (rows lin; ang in base_link axes, columns KIN_JOINT_NAMES)."""
        fid = self._frame(frame)
        Jq = pin.computeFrameJacobian(
            self.model, self.data, self.configuration(q14, torso), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        J = np.zeros((6, len(KIN_JOINT_NAMES)))
        J[:, self._valid] = Jq[:, self._kin_to_q[self._valid]]
        return J

    def pose_and_jacobian(
        self, frame: str, q14: np.ndarray, torso: Sequence[float] | None = None, side: Side | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(4x4 pose, Jacobian) from one kinematics pass: the fast path for control loops.

        The Jacobian is 6 x 6 over `side`'s arm joints if `side` is given, else 6 x 17 (`jacobian`).
        """
        fid = self._frame(frame)
        Jq = pin.computeFrameJacobian(
            self.model, self.data, self.configuration(q14, torso), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        T = pin.updateFramePlacement(self.model, self.data, fid).homogeneous
        if side is not None:
            return T, Jq[:, self._arm_v[side]]
        J = np.zeros((6, len(KIN_JOINT_NAMES)))
        J[:, self._valid] = Jq[:, self._kin_to_q[self._valid]]
        return T, J

    def arm_jacobian(self, side: Side, frame: str, q14: np.ndarray, torso: Sequence[float] | None = None) -> np.ndarray:
        """6 x 6 Jacobian of `frame` w.r.t. one arm's joints (same row convention as `jacobian`)."""
        fid = self._frame(frame)
        Jq = pin.computeFrameJacobian(
            self.model, self.data, self.configuration(q14, torso), fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        J: np.ndarray = Jq[:, self._arm_v[side]]
        return J

    # ------------------------------------------------------------------ IK
    def ik(
        self,
        side: Side,
        target: np.ndarray | pin.SE3,
        q_seed: np.ndarray,
        *,
        frame: str | None = None,
        torso: Sequence[float] | None = None,
        pos_tol: float = 1e-4,
        rot_tol: float = 1e-3,
        rot_weight: float = 0.3,
        damping: float = 1e-3,
        max_iters: int = 150,
        restarts: int = 40,
        margin: float = 1e-3,
        seed: int = 0,
    ) -> IKResult:
        """Damped least-squares IK of one arm to a 4x4 `target` pose of `frame` in base_link.

        frame: default the side's grasp centre (`<side>_grasp`); any frame on that arm works.
        Tries `q_seed`'s arm first, then up to `restarts` uniform random seeds (deterministic from
        `seed`), and returns the first solution under (pos_tol [m], rot_tol [rad]), or else the best one.
        An attempt that gains < 5 % in 20 iterations (a limit or singularity) moves to the next seed.
        Joint limits of load_joint_limits() (shrunk by `margin` rad) are respected on every
        iterate: a joint at a bound that the step pushes outwards is frozen for that step.
        rot_weight [m/rad] scales the orientation error against the position error.
        """
        if side not in SIDES:
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        frame = frame or GRASP_FRAMES[side]
        fid = self._frame(frame)
        if not frame.startswith(side):
            raise ValueError(f"frame {frame!r} is not on the {side} arm")
        Tt = _se3(target)
        q_seed = np.asarray(q_seed, dtype=float)
        q = self.configuration(q_seed, torso)
        idx = self._arm_v[side]
        lo, hi = self.arm_lower[side] + margin, self.arm_upper[side] - margin
        rng = np.random.default_rng(seed)
        w = np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight])
        best: tuple[float, np.ndarray, float, float] | None = None
        total = 0
        for attempt in range(restarts + 1):
            qa = np.clip(q[idx], lo, hi) if attempt == 0 else rng.uniform(lo, hi)
            attempt_best, since = np.inf, 0
            for it in range(max_iters):
                q[idx] = qa
                J = pin.computeFrameJacobian(self.model, self.data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[
                    :, idx
                ]
                T = pin.updateFramePlacement(self.model, self.data, fid)
                e = np.concatenate([Tt.translation - T.translation, pin.log3(Tt.rotation @ T.rotation.T)])
                pe, re = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
                score = pe + rot_weight * re
                if best is None or score < best[0]:
                    best = (score, qa.copy(), pe, re)
                if pe < pos_tol and re < rot_tol:
                    total += it
                    return IKResult(self._with_arm(q_seed, side, qa), True, pe, re, total, attempt)
                if score < 0.95 * attempt_best:
                    attempt_best, since = score, 0
                elif (since := since + 1) > 20:  # stalled (a limit or a singularity): restart
                    break
                we, Jw = w * e, w[:, None] * J
                free = np.ones(6, dtype=bool)
                for _ in range(3):  # freeze joints that sit at a bound and would be pushed out
                    Jf = Jw[:, free]
                    lam = damping + 0.05 * min(1.0, float(np.linalg.norm(we)))  # more damping far away
                    dq = np.zeros(6)
                    dq[free] = Jf.T @ np.linalg.solve(Jf @ Jf.T + lam**2 * np.eye(6), we)
                    out = ((qa <= lo + 1e-9) & (dq < 0)) | ((qa >= hi - 1e-9) & (dq > 0))
                    if not np.any(out & free):
                        break
                    free &= ~out
                n = float(np.max(np.abs(dq)))
                if n > 0.4:  # keep steps local so the linearisation holds
                    dq *= 0.4 / n
                qa = np.clip(qa + dq, lo, hi)
            total += it + 1
        assert best is not None
        _, qa, pe, re = best
        return IKResult(self._with_arm(q_seed, side, qa), False, pe, re, total, restarts)

    @staticmethod
    def _with_arm(q14: np.ndarray, side: Side, arm: np.ndarray) -> np.ndarray:
        out = np.array(q14, dtype=float, copy=True)
        out[arm_slice(side)] = arm
        return out


def grasp_pose(position: Sequence[float], pitch: float = np.pi / 2, heading: float = 0.0) -> np.ndarray:
    """4x4 pose of a grasp frame (`<side>_grasp`) at `position` in base_link.

    The approach axis (gripper x) points along `heading` (rad about world z, 0 = forward, +x)
    tilted down by `pitch` (0 = horizontal, pi/2 = straight down, the default); the finger
    opening axis (gripper y) stays horizontal, and the gripper's z axis - the side the D405
    sits on - points up/away, as on the real arm. Straight down with heading 0: fingers open
    along world y, the wrist camera sits on the far side (+x) and looks back at the fingers.
    """
    cp, sp, ch, sh = np.cos(pitch), np.sin(pitch), np.cos(heading), np.sin(heading)
    x = np.array([cp * ch, cp * sh, -sp])
    y = np.array([-sh, ch, 0.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, np.cross(x, y)
    T[:3, 3] = np.asarray(position, dtype=float)
    return T
