"""SafetyEnvelope: what the streamer may command, and which chunks it may follow.

Limits come from robot_description/config/joint_limits.yaml (load_joint_limits). The envelope
keeps commands `position_margin` inside the position limits, scales velocity/acceleration/jerk
by `limit_scale` for normal motion (the e-stop brakes with the full limits), and refuses a bad
chunk as a whole with a specific ChunkRejected instead of clamping it into something the policy
never asked for.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, JOINT_NAMES, JointLimits, load_joint_limits

from .chunk import ActionChunk, ChunkReference
from .errors import ChunkRejected, RejectReason


@dataclass(frozen=True)
class SafetyConfig:
    position_margin: float = 0.05  # rad: arm commands stay this far inside the position limits
    gripper_margin: float = 0.0  # gripper units (0..100) kept inside the gripper range
    limit_scale: float = 1.0  # (0, 1]: scales max v/a/j while following/holding; e-stop uses 1
    max_jump: float = 0.35  # rad: arm |first target used - current command| above this rejects
    max_step_velocity_factor: float = 2.0  # arm step-to-step |dq|/dt above k x max_velocity rejects
    max_future: float = 0.5  # s: a stamp later than now + this rejects (clocks disagree)
    tracking_error_threshold: float = 0.25  # rad: arm |feedback - command| counted as a fault; <= 0 off
    tracking_error_cycles: int = 10  # consecutive faulty cycles before the controlled stop

    def __post_init__(self) -> None:
        if not 0.0 < self.limit_scale <= 1.0:
            raise ValueError(f"limit_scale must be in (0, 1], got {self.limit_scale}")
        if self.position_margin < 0 or self.gripper_margin < 0:
            raise ValueError("position_margin and gripper_margin must be >= 0")
        if self.max_jump <= 0 or self.max_step_velocity_factor <= 0 or self.max_future < 0:
            raise ValueError("max_jump and max_step_velocity_factor must be > 0, max_future >= 0")
        if self.tracking_error_cycles < 1:
            raise ValueError(f"tracking_error_cycles must be >= 1, got {self.tracking_error_cycles}")


@dataclass(frozen=True)
class KinematicLimits:
    """14-D bounds on |velocity|, |acceleration|, |jerk| for one mode of motion."""

    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray

    def scaled(self, k: float) -> KinematicLimits:
        return KinematicLimits(self.max_velocity * k, self.max_acceleration * k, self.max_jerk * k)

    @cached_property
    def _both_directions(self) -> tuple[np.ndarray, np.ndarray]:
        return np.tile(self.max_acceleration, 2), np.tile(self.max_jerk, 2)


def stopping_velocity(distance: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray) -> np.ndarray:
    """Largest speed (at zero acceleration) from which a jerk-limited stop covers <= `distance`.

    Stopping from v with |a| <= A, |j| <= J takes v^2/(2A) + vA/(2J) when v >= A^2/J and
    v * sqrt(v/J) below it; this is the inverse of that distance.
    """
    d = np.maximum(np.asarray(distance, dtype=float), 0.0)
    a, j = max_acceleration, max_jerk
    big = 0.5 * (-a * a / j + np.sqrt((a * a / j) ** 2 + 8.0 * a * d))
    small = np.cbrt(d * d * j)
    v: np.ndarray = np.where(d >= a**3 / j**2, big, small)
    return v


class SafetyEnvelope:
    def __init__(self, config: SafetyConfig = SafetyConfig(), limits: JointLimits | None = None) -> None:
        self.config = config
        self.joint_limits = limits if limits is not None else load_joint_limits()
        lim = self.joint_limits
        margin = np.zeros(len(JOINT_NAMES))
        margin[list(ARM_INDICES)] = config.position_margin
        margin[list(GRIPPER_INDICES)] = config.gripper_margin
        if np.any(lim.lower + margin >= lim.upper - margin):
            raise ValueError("position/gripper margin leaves no room between the joint limits")
        self.lower = lim.lower + margin  # commands stay within [lower, upper]
        self.upper = lim.upper - margin
        self.stopping = KinematicLimits(lim.max_velocity.copy(), lim.max_acceleration.copy(), lim.max_jerk.copy())
        self.following = self.stopping.scaled(config.limit_scale)
        self.arm = np.zeros(len(JOINT_NAMES), dtype=bool)
        self.arm[list(ARM_INDICES)] = True

    # ---- chunk validation
    def validate(
        self,
        chunk: ActionChunk,
        now: float,
        command: np.ndarray,
        last_stamp: float | None,
        chunk_timeout: float,
    ) -> ChunkReference:
        """Check `chunk` against the envelope; return the reference to follow or raise ChunkRejected.

        Targets between the joint limits and the margin are moved onto the margin (the margin is
        the envelope's own, the chunk is still a legal request); beyond the limits the chunk is refused.
        """
        q = np.asarray(chunk.positions, dtype=float)
        tfs = np.asarray(chunk.times_from_start, dtype=float)
        if q.ndim == 0 or q.shape[0] == 0:
            raise ChunkRejected(RejectReason.EMPTY, "the chunk has no points")
        names = tuple(chunk.joint_names)
        if names != JOINT_NAMES:
            bad = next(
                (i for i, (a, b) in enumerate(zip(names, JOINT_NAMES, strict=False)) if a != b),
                min(len(names), len(JOINT_NAMES)),
            )  # strict=False: lengths may differ: finds the first mismatch, else the shorter length
            got = names[bad] if bad < len(names) else "<missing>"
            want = JOINT_NAMES[bad] if bad < len(JOINT_NAMES) else "<none>"
            raise ChunkRejected(
                RejectReason.JOINT_NAMES,
                f"expected the {len(JOINT_NAMES)} names of JOINT_NAMES in order, got {len(names)}; "
                f"first mismatch at index {bad}: {got!r} instead of {want!r}",
            )
        if q.ndim != 2 or q.shape[1] != len(JOINT_NAMES):
            raise ChunkRejected(RejectReason.SHAPE, f"positions must be N x {len(JOINT_NAMES)}, got shape {q.shape}")
        if tfs.shape != (q.shape[0],):
            raise ChunkRejected(RejectReason.SHAPE, f"{q.shape[0]} points but {tfs.size} times_from_start")
        if not np.isfinite(chunk.stamp) or not np.all(np.isfinite(tfs)):
            raise ChunkRejected(RejectReason.NON_FINITE, "stamp or time_from_start is NaN/inf")
        nonfinite = np.argwhere(~np.isfinite(q))
        if nonfinite.size:
            i, j = nonfinite[0]
            raise ChunkRejected(
                RejectReason.NON_FINITE,
                f"{len(nonfinite)} NaN/inf targets, first at step {i} joint {JOINT_NAMES[j]!r} "
                "(a JointTrajectory point shorter than the joint list shows up as NaN)",
            )
        if tfs[0] < 0 or np.any(np.diff(tfs) <= 0):
            raise ChunkRejected(
                RejectReason.TIMING,
                f"time_from_start must start >= 0 and increase strictly, got {np.round(tfs, 4).tolist()}",
            )
        if last_stamp is not None and chunk.stamp < last_stamp:
            raise ChunkRejected(
                RejectReason.OUT_OF_ORDER,
                f"stamp {chunk.stamp:.6f} is older than the chunk in use ({last_stamp:.6f}); chunks must arrive in order",
            )
        if last_stamp is not None and chunk.stamp == last_stamp:
            raise ChunkRejected(RejectReason.DUPLICATE_STAMP, f"stamp {chunk.stamp:.6f} was already received")
        end = chunk.stamp + tfs[-1]
        if end < now - chunk_timeout:
            raise ChunkRejected(
                RejectReason.STALE,
                f"the chunk ended {now - end:.3f} s ago (chunk_timeout {chunk_timeout} s): inference too slow or clocks disagree",
            )
        if chunk.stamp > now + self.config.max_future:
            raise ChunkRejected(
                RejectReason.FUTURE_STAMP,
                f"stamp is {chunk.stamp - now:.3f} s in the future (max_future {self.config.max_future} s): clocks disagree",
            )
        lim = self.joint_limits
        outside = np.argwhere((q < lim.lower) | (q > lim.upper))
        if outside.size:
            i, j = outside[0]
            raise ChunkRejected(
                RejectReason.OUT_OF_RANGE,
                f"step {i} joint {JOINT_NAMES[j]!r} = {q[i, j]:.4f} is outside [{lim.lower[j]:.4f}, {lim.upper[j]:.4f}] "
                "(joint_limits.yaml); check the policy's units and unnormalisation",
            )
        if q.shape[0] > 1:
            speed = np.abs(np.diff(q, axis=0)) / np.diff(tfs)[:, None]
            allowed = self.config.max_step_velocity_factor * lim.max_velocity
            fast = np.argwhere((speed > allowed) & self.arm)
            if fast.size:
                i, j = fast[0]
                raise ChunkRejected(
                    RejectReason.STEP_VELOCITY,
                    f"step {i}->{i + 1} of {JOINT_NAMES[j]!r} needs {speed[i, j]:.2f} rad/s, more than "
                    f"{self.config.max_step_velocity_factor} x max_velocity ({lim.max_velocity[j]:.2f})",
                )
        ref = ChunkReference(np.clip(q, self.lower, self.upper), chunk.stamp + tfs, chunk.stamp)
        first = ref.sample(now)[0]
        jump = np.abs(first - np.asarray(command, dtype=float))
        far = np.argwhere((jump > self.config.max_jump) & self.arm).ravel()
        if far.size:
            j = far[0]
            raise ChunkRejected(
                RejectReason.JUMP,
                f"the target for now of {JOINT_NAMES[j]!r} is {jump[j]:.3f} rad from the current command "
                f"(max_jump {self.config.max_jump}); is the chunk in the robot's joint order and units?",
            )
        return ref

    def needs_margin_clip(self, chunk: ActionChunk) -> bool:
        q = np.asarray(chunk.positions, dtype=float)
        return bool(np.any((q < self.lower) | (q > self.upper)))

    # ---- targets the planner can reach without leaving the position limits
    def reachable_target(
        self, position: np.ndarray, velocity: np.ndarray, limits: KinematicLimits
    ) -> tuple[np.ndarray, np.ndarray]:
        """Clip a target state into the envelope: no faster towards a limit than a stop in the room left allows."""
        p = np.minimum(np.maximum(position, self.lower), self.upper)
        n = p.size
        # Both directions in one call (28 values): this runs every control cycle.
        room = stopping_velocity(np.concatenate([self.upper - p, p - self.lower]), *limits._both_directions)
        v_up = np.minimum(room[:n], limits.max_velocity)
        v_down = np.minimum(room[n:], limits.max_velocity)
        return p, np.minimum(np.maximum(velocity, -v_down), v_up)
