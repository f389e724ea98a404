"""Cartesian jogging of the R1 Lite's hands: keys (or a gamepad) -> safe 14-D joint targets.

    jog = CartesianJogger(q_feedback)                 # starts where the robot is
    jog.press(Jog(axis=2, sign=+1), now)              # "up" for key_hold_s (a repeat extends it)
    q14 = jog.step(now)                               # call at JogConfig.rate_hz; publish q14

Each step moves the active hand's goal pose (its grasp centre, `<side>_grasp`) along the pressed
axes in base_link at the speed scale, keeps it inside the workspace box, solves the project's
pinocchio IK for it (seeded from the last solution, joint limits shrunk by position_margin) and
slews the commanded joints towards the solution within limit_fraction of the joint velocity and
acceleration limits of load_joint_limits() (the streamer's limits), braking in time to stop on it.
So whatever is pressed, the command never leaves the joint limits, never moves faster or
accelerates harder than allowed, and the hand never leaves the box.

Failures hold: a goal the IK cannot reach (or only outside the joint limits) is not taken, the
hand stays where it was and `status().warnings` says why; the goal never runs ahead of the hand
by more than max_lag_m / max_lag_rad (the slew limit), so releasing a key stops the hand within
a few cm, and the commanded hand follows the goal's straight line closely.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from atomvla_core.robot.kinematics import GRASP_FRAMES, R1LiteKinematics
from atomvla_core.robot.spec import (
    ACTION_DIM,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    SIDES,
    JointLimits,
    Side,
    arm_slice,
    gripper_index,
    home_position,
    load_joint_limits,
)

from .keymap import FASTER, GRIPPER_TOGGLE, HOME, READY, SLOWER, SWITCH_ARM, Jog


@dataclass(frozen=True)
class JogConfig:
    """Teleop parameters (metres, seconds, rad). The defaults suit table-top pick and place."""

    rate_hz: float = 50.0  # step() rate: command publishing rate
    linear_speed: float = 0.06  # m/s of the hand at speed scale 1
    angular_speed: float = 0.4  # rad/s at speed scale 1
    speed_scales: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
    speed_index: int = 2  # into speed_scales at start
    # A key press moves the hand this long; a terminal's auto-repeat (~30/s after ~0.3-0.5 s)
    # extends it, so holding a key moves steadily and releasing it stops within this time.
    key_hold_s: float = 0.12
    # Box the grasp centre stays in (base_link, m): above the table top (z 0.72) and inside the
    # reach of either arm (robot_description/README.md, "workspace").
    workspace_min: tuple[float, float, float] = (0.25, -0.60, 0.735)
    workspace_max: tuple[float, float, float] = (0.80, 0.60, 1.30)
    # The goal never leaves the box; the commanded hand, which brakes within the joint
    # acceleration limits when the goal turns, may pass it by this much (at the fastest speed
    # scale; tests/unit/test_teleop_jogger.py checks it). The box bounds Cartesian jogs: home and
    # ready are joint-space moves to fixed poses inside it, bounded by the joint limits, and their
    # path may bow out of the box (measured: 2.4 cm above it, home from a raised, turned hand); a
    # jog that interrupts one starts from the hand clipped into the box.
    box_overshoot_m: float = 0.02
    limit_fraction: float = 0.5  # of the joint velocity / acceleration limits
    position_margin: float = 0.05  # rad inside the joint position limits (the streamer's margin)
    max_lag_m: float = 0.02  # the goal waits when it is this far ahead of the commanded hand
    max_lag_rad: float = 0.05  # ... or turned this far ahead of it
    ik_pos_tol: float = 2e-3  # m: a goal solved worse than this is out of reach
    ik_rot_tol: float = 2e-2  # rad
    warning_s: float = 1.5  # how long a warning stays on screen
    # The ready pose ([p]): the grasp centre here (left arm; y mirrored for the right), gripper
    # pointing straight down, reached by a joint-space move. Jogging alone from the start pose
    # (hand pointing forward, wrist near joint 4's limit) cannot turn the hand down: the local IK
    # stops at the limit, and only a move to another IK branch gets there.
    ready_xyz: tuple[float, float, float] = (0.48, 0.20, 0.90)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0 or not self.linear_speed > 0 or not self.angular_speed > 0:
            raise ValueError("rate_hz, linear_speed and angular_speed must be > 0")
        if not self.speed_scales or any(s <= 0 for s in self.speed_scales):
            raise ValueError(f"speed_scales must be positive, got {self.speed_scales}")
        if self.speed_index not in range(len(self.speed_scales)):
            raise ValueError(f"speed_index {self.speed_index} outside speed_scales {self.speed_scales}")
        if not 0 < self.limit_fraction <= 1:
            raise ValueError(f"limit_fraction must be in (0, 1], got {self.limit_fraction}")
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max, strict=True)):
            raise ValueError(f"workspace_min {self.workspace_min} must be below workspace_max {self.workspace_max}")
        if self.key_hold_s <= 0 or self.max_lag_m <= 0 or self.max_lag_rad <= 0:
            raise ValueError("key_hold_s, max_lag_m and max_lag_rad must be > 0")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class TeleopStatus:
    """What the operator's screen shows."""

    active: Side
    speed_scale: float
    grippers: dict[str, str]  # side -> "open" | "closed" | "opening" | "closing"
    hand_xyz: np.ndarray  # active grasp centre (m, base_link), of the commanded joints
    moving: bool
    homing: bool
    warnings: list[str] = field(default_factory=list)


def _rotation(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation by the vector w (rad) in base_link axes."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def solve_ready_poses(
    kin: R1LiteKinematics, cfg: JogConfig, home: np.ndarray | None = None, sides: tuple[Side, ...] = SIDES
) -> dict[str, np.ndarray | None]:
    """The ready pose ([p]) of each side: 14-D joints with the hand at cfg.ready_xyz (y mirrored for
    the right arm) pointing straight down, or None where the IK finds none."""
    from atomvla_core.robot.kinematics import grasp_pose

    seed = np.asarray(home if home is not None else home_position(), dtype=float)
    out: dict[str, np.ndarray | None] = {}
    x, y, z = cfg.ready_xyz
    for side in sides:
        T = grasp_pose([x, y if side == "left" else -y, z], np.pi / 2, 0.0)
        r = kin.ik(side, T, seed, margin=cfg.position_margin + 0.05, restarts=40)
        out[side] = r.q if r.success else None
    return out


def _angle(R: np.ndarray) -> float:
    """Rotation angle (rad) of a rotation matrix."""
    return float(np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)))


def braking_speed(distance: np.ndarray, max_acceleration: np.ndarray, dt: float) -> np.ndarray:
    """Largest speed from which braking at max_acceleration, one step of dt at a time, stops within
    `distance`: v^2 / (2a) + v dt / 2 = d (the discrete-time stopping distance)."""
    a = max_acceleration
    return np.asarray(a * (np.sqrt(0.25 * dt * dt + 2.0 * np.maximum(distance, 0.0) / a) - 0.5 * dt))


class CartesianJogger:
    """See the module docstring. Not thread-safe: call press() and step() from one thread."""

    def __init__(
        self,
        q_start: np.ndarray,
        config: JogConfig = JogConfig(),
        *,
        active: Side = "left",
        kinematics: R1LiteKinematics | None = None,
        limits: JointLimits | None = None,
        home: np.ndarray | None = None,
        ready: dict[str, np.ndarray | None] | None = None,
    ) -> None:
        if active not in SIDES:
            raise ValueError(f"active must be 'left' or 'right', got {active!r}")
        q = np.asarray(q_start, dtype=float)
        if q.shape != (ACTION_DIM,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q_start must be a finite 14-D joint vector, got shape {q.shape}")
        self.cfg = config
        self.kin = kinematics or R1LiteKinematics()
        self.limits = limits or load_joint_limits()
        lim = self.limits
        margin = np.full(ACTION_DIM, config.position_margin)
        for s in SIDES:
            margin[gripper_index(s)] = 0.0
        self._lo, self._hi = lim.lower + margin, lim.upper - margin
        self._vmax = config.limit_fraction * lim.max_velocity
        self._amax = config.limit_fraction * lim.max_acceleration
        self.home = np.asarray(home if home is not None else home_position(), dtype=float)
        # start inside the margins: a robot resting a hair outside them is pulled in, slowly
        self.q = q.copy()
        self.v = np.zeros(ACTION_DIM)
        self.q_goal = np.clip(q, self._lo, self._hi)
        self.goal = {s: self._hand(self.q_goal, s) for s in SIDES}
        self.active: Side = active
        self.speed_index = config.speed_index
        self._jog = np.zeros(6)
        self._jog_until = np.full(6, -np.inf)
        self._homing = {s: False for s in SIDES}  # a joint-space move (home / ready) under way
        # ready poses per side (solve_ready_poses; a 40-restart IK each: solve once, pass them on)
        self._ready: dict[str, np.ndarray | None] = dict(ready) if ready else {}
        self._warnings: dict[str, float] = {}
        self._last_step: float | None = None
        self.ik_failures = 0
        self.box_clamps = 0

    # ------------------------------------------------------------------ input
    @property
    def speed_scale(self) -> float:
        return self.cfg.speed_scales[self.speed_index]

    def press(self, action: Jog | str, now: float | None = None) -> None:
        """Apply one key's meaning (keymap.decode_key); recording events are not the jogger's."""
        now = time.monotonic() if now is None else now
        if isinstance(action, Jog):
            self._take_over_from_joint_move()
            # a press of the opposite direction cancels the current one at once
            self._jog[action.axis] = action.sign
            self._jog_until[action.axis] = now + self.cfg.key_hold_s
        elif action == GRIPPER_TOGGLE:
            gi = gripper_index(self.active)
            closing = self.q_goal[gi] > 0.5 * (GRIPPER_OPEN + GRIPPER_CLOSED)
            self.q_goal[gi] = GRIPPER_CLOSED if closing else GRIPPER_OPEN
        elif action == SWITCH_ARM:
            self._stop_jog()
            self.active = "right" if self.active == "left" else "left"
        elif action == SLOWER:
            self.speed_index = max(0, self.speed_index - 1)
        elif action == FASTER:
            self.speed_index = min(len(self.cfg.speed_scales) - 1, self.speed_index + 1)
        elif action in (HOME, READY):
            sl = arm_slice(self.active)
            target = self.home if action == HOME else self.ready_pose(self.active)
            if target is None:
                self.warn("ready pose: no IK solution", now)
                return
            self._stop_jog()
            self._homing[self.active] = True
            self.q_goal[sl] = np.clip(target[sl], self._lo[sl], self._hi[sl])
        else:
            raise ValueError(f"not a teleop action: {action!r}")

    def ready_pose(self, side: Side) -> np.ndarray | None:
        """14-D joints with `side`'s hand at cfg.ready_xyz pointing down, or None if unreachable."""
        if side not in self._ready:
            self._ready.update(solve_ready_poses(self.kin, self.cfg, self.home, sides=(side,)))
        return self._ready[side]

    def in_joint_move(self, side: Side) -> bool:
        """Is `side` on a home / ready move (joint space, not bounded by the workspace box)?"""
        return self._homing[side]

    def ready_poses(self) -> dict[str, np.ndarray | None]:
        return {s: self.ready_pose(s) for s in SIDES}

    def halt(self) -> None:
        """Forget the motion under way (velocity, held keys): the robot is at rest where the command is."""
        self.v[:] = 0.0
        self._stop_jog()

    def set_twist(self, twist: np.ndarray, now: float | None = None, hold_s: float | None = None) -> None:
        """Analog jog (a gamepad's sticks): each axis in [-1, 1] of the speed, for hold_s (default
        key_hold_s) unless renewed; all zeros stops at once."""
        now = time.monotonic() if now is None else now
        v = np.clip(np.nan_to_num(np.asarray(twist, dtype=float).reshape(6)), -1.0, 1.0)
        if np.any(v):
            self._take_over_from_joint_move()
        self._jog[:] = v
        self._jog_until[:] = now + (self.cfg.key_hold_s if hold_s is None else hold_s)

    def _take_over_from_joint_move(self) -> None:
        """A jog interrupts a home / ready move: the active arm stops where the command is and the
        Cartesian goal starts from its hand, clipped into the workspace box (a joint-space move
        may bow out of the box; the goal never starts outside it, so the jog pulls the hand back)."""
        side = self.active
        if not self._homing[side]:
            return
        self._homing[side] = False
        sl = arm_slice(side)
        self.q_goal[sl] = self.q[sl]
        goal = self._hand(self.q, side)
        goal[:3, 3] = np.clip(goal[:3, 3], self.cfg.workspace_min, self.cfg.workspace_max)
        self.goal[side] = goal

    def _stop_jog(self) -> None:
        self._jog[:] = 0.0
        self._jog_until[:] = -np.inf

    def warn(self, text: str, now: float) -> None:
        self._warnings[text] = now + self.cfg.warning_s

    # ------------------------------------------------------------------ the loop
    def step(self, now: float | None = None) -> np.ndarray:
        """Advance one control period; returns the 14-D command (arm rad, grippers 0..100)."""
        cfg = self.cfg
        now = time.monotonic() if now is None else now
        dt = cfg.dt  # fixed: the limits are per command period whatever the caller's jitter
        self._last_step = now
        self._jog[self._jog_until < now] = 0.0
        side = self.active
        if np.any(self._jog) and not self._homing[side]:
            self._move_goal(side, dt, now)
        self._slew(dt)
        for s in SIDES:
            sl = arm_slice(s)
            if (
                self._homing[s]
                and np.all(np.abs(self.q[sl] - self.q_goal[sl]) < 1e-4)
                and np.all(np.abs(self.v[sl]) < 1e-3)
            ):
                self._homing[s] = False
                self.goal[s] = self._hand(self.q, s)
        return self.q.copy()

    def _move_goal(self, side: Side, dt: float, now: float) -> None:
        cfg = self.cfg
        hand = self._hand(self.q, side)
        lag_m = np.linalg.norm(self.goal[side][:3, 3] - hand[:3, 3])
        lag_rad = _angle(self.goal[side][:3, :3] @ hand[:3, :3].T)
        if lag_m > cfg.max_lag_m or lag_rad > cfg.max_lag_rad:
            return  # the slew limit is behind: wait for the hand
        scale = self.speed_scale
        new = self.goal[side].copy()
        step = self._jog[:3] * cfg.linear_speed * scale * dt
        target = new[:3, 3] + step
        lo, hi = np.asarray(cfg.workspace_min), np.asarray(cfg.workspace_max)
        # never further out than now: a hand that starts outside the box may only move back in
        lo_now, hi_now = np.minimum(lo, new[:3, 3]), np.maximum(hi, new[:3, 3])
        clamped = np.clip(target, lo_now, hi_now)
        if np.any(np.abs(clamped - target) > 1e-12):
            self.box_clamps += 1
            axes = [n for n, c in zip("xyz", np.abs(clamped - target) > 1e-12, strict=True) if c]
            self.warn(f"workspace box: {', '.join(axes)} at its limit", now)
        new[:3, 3] = clamped
        new[:3, :3] = _rotation(self._jog[3:] * cfg.angular_speed * scale * dt) @ new[:3, :3]
        sl = arm_slice(side)
        r = self.kin.ik(
            side,
            new,
            self.q_goal,
            restarts=0,
            max_iters=40,
            pos_tol=1e-4,
            rot_tol=1e-3,
            margin=cfg.position_margin,
        )
        if r.pos_err > cfg.ik_pos_tol or r.rot_err > cfg.ik_rot_tol:
            self.ik_failures += 1
            self.warn("IK: target out of reach (or at a joint limit), holding", now)
            return
        self.goal[side] = new
        self.q_goal[sl] = np.clip(r.q[sl], self._lo[sl], self._hi[sl])

    def _slew(self, dt: float) -> None:
        """Velocity- and acceleration-limited motion of the command towards q_goal, braking in time.

        Each arm moves as one: its joints' velocity (and velocity change) are scaled together, so
        the command goes straight towards the goal in joint space and the hand stays on the goal's
        path (per-joint limits would let a fast wrist run ahead of a slow shoulder and swing the
        hand centimetres off it)."""
        d = self.q_goal - self.q
        cap = np.minimum(self._vmax, braking_speed(np.abs(d), self._amax, dt))
        v_want = np.clip(d / dt, -cap, cap)  # grippers: each on its own
        for side in SIDES:
            sl = arm_slice(side)
            v_full = d[sl] / dt
            moving = np.abs(v_full) > 1e-12
            scale = min(1.0, float(np.min(cap[sl][moving] / np.abs(v_full[moving])))) if np.any(moving) else 1.0
            v_want[sl] = scale * v_full
        # never faster towards a position limit than a stop before it allows: a goal that flips
        # (gripper toggled mid-stroke, home pressed mid-jog) may overshoot the goal, never a limit
        # (braking_speed is the continuous-time inverse; a stop in whole steps runs up to a dt^2 / 8
        # further, so that much is kept back)
        slack = self._amax * dt * dt / 8.0
        v_lo = -braking_speed(self.q - self._lo - slack, self._amax, dt)
        v_hi = braking_speed(self._hi - self.q - slack, self._amax, dt)
        v_want = np.clip(v_want, v_lo, v_hi)
        dv = v_want - self.v
        for side in SIDES:
            sl = arm_slice(side)
            over = np.abs(dv[sl]) / (self._amax[sl] * dt)
            if over.max() > 1.0:
                dv[sl] /= over.max()
        amax_dt = self._amax * dt
        v_new = self.v + np.clip(dv, -amax_dt, amax_dt)
        # the arm-wide scaling above shares the acceleration budget out, which can leave a joint
        # near its position limit braking less than it must (another joint needing a larger
        # change): that joint brakes on its own, the limit before the straight joint-space path
        v_new = np.clip(np.clip(v_new, v_lo, v_hi), self.v - amax_dt, self.v + amax_dt)
        # within the kept-back slack of the goal and slow: land on it (|dv| <= 5/8 a dt now, and
        # <= a dt / 8 when stopping next step), so a goal on a limit (gripper 0 or 100) is reached
        land = (np.abs(d) <= slack + 1e-12) & (np.abs(self.v) <= 0.5 * self._amax * dt)
        v_new[land] = d[land] / dt
        self.v = v_new
        self.q = self.q + v_new * dt
        self.q[land] = self.q_goal[land]

    # ------------------------------------------------------------------ read-outs
    def _hand(self, q14: np.ndarray, side: Side) -> np.ndarray:
        return self.kin.pose(GRASP_FRAMES[side], q14)

    def hand_pose(self, side: Side | None = None) -> np.ndarray:
        """4x4 pose of the grasp centre of the commanded joints."""
        return self._hand(self.q, side or self.active)

    def status(self, now: float | None = None) -> TeleopStatus:
        now = time.monotonic() if now is None else now
        self._warnings = {w: t for w, t in self._warnings.items() if t >= now}
        grippers: dict[str, str] = {}
        for s in SIDES:
            gi = gripper_index(s)
            goal_open = self.q_goal[gi] > 0.5 * (GRIPPER_OPEN + GRIPPER_CLOSED)
            arrived = abs(self.q[gi] - self.q_goal[gi]) < 0.5
            grippers[s] = ("open" if goal_open else "closed") if arrived else ("opening" if goal_open else "closing")
        return TeleopStatus(
            active=self.active,
            speed_scale=self.speed_scale,
            grippers=grippers,
            hand_xyz=self.hand_pose()[:3, 3].copy(),
            moving=bool(np.any(np.abs(self.v) > 1e-9)),
            homing=self._homing[self.active],
            warnings=sorted(self._warnings),
        )
