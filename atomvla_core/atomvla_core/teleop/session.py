"""TeleopSession: what `atomvla teleop` does between the robot's feedback and its command topics,
ROS-free (the node only converts messages and publishes what step() returns).

- Nothing is commanded before feedback of both arms and grippers has arrived: the jogger starts
  where the robot is.
- Feedback older than feedback_timeout_s pauses: step() returns None (publish nothing; the robot
  holds its last target). When it is back, the jogger carries on (goals, a home/ready move) if the
  robot stands where the command left it (every arm joint within resync_tolerance), at rest: the
  robot stood still during the gap, so the command restarts from zero velocity. Otherwise the
  jogger starts over from the fresh feedback, never from a stale pose.
- An e-stop latches: nothing is commanded again in this session (restart the console).
- Malformed feedback is counted and ignored; an exception inside the jogger is counted, pauses
  the session and is shown, instead of killing the control loop silently.
"""

from __future__ import annotations

import threading
from collections import Counter

import numpy as np

from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.robot.spec import ACTION_DIM, SIDES, Side, arm_slice, gripper_index

from .jogger import CartesianJogger, JogConfig, TeleopStatus, solve_ready_poses
from .keymap import Jog

PARTS = tuple(f"{k}_{s}" for k in ("arm", "gripper") for s in SIDES)
_ARMS = np.r_[0:6, 7:13]


class TeleopSession:
    """Thread-safe: feedback, input and step() may come from different threads."""

    def __init__(
        self,
        config: JogConfig | None = None,
        active: Side = "left",
        feedback_timeout_s: float = 0.5,
        resync_tolerance: float = 0.1,
        kinematics: R1LiteKinematics | None = None,
    ) -> None:
        self.config = config = config or JogConfig()
        self.active: Side = active
        self.feedback_timeout_s = feedback_timeout_s
        self.resync_tolerance = resync_tolerance
        self.kin = kinematics or R1LiteKinematics()
        self.jogger: CartesianJogger | None = None
        self.counts: Counter[str] = Counter()
        self.estopped = False
        self.last_error: str | None = None
        self._paused = False
        self._fb = np.full(ACTION_DIM, np.nan)
        self._fb_time: dict[str, float] = {}
        self._ready = solve_ready_poses(self.kin, config)  # once, before the loop runs (40-restart IKs)
        self._lock = threading.Lock()

    # ---- inputs
    def feedback(self, part: str, values, now: float) -> bool:
        """part: 'arm_left' | 'arm_right' | 'gripper_left' | 'gripper_right'. False (counted) if malformed."""
        kind, side = part.split("_", 1)
        n = 6 if kind == "arm" else 1
        v = np.asarray(values, dtype=float).reshape(-1)
        if part not in PARTS or v.size < n or not np.all(np.isfinite(v[:n])):
            self.counts["bad_feedback"] += 1
            return False
        with self._lock:
            if kind == "arm":
                self._fb[arm_slice(side)] = v[:6]  # type: ignore[arg-type]
            else:
                self._fb[gripper_index(side)] = v[0]  # type: ignore[arg-type]
            self._fb_time[part] = now
        return True

    def stale_parts(self, now: float) -> list[str]:
        return [p for p in PARTS if now - self._fb_time.get(p, -1e9) > self.feedback_timeout_s]

    def estop(self) -> None:
        with self._lock:
            self.estopped = True
            self.counts["estop"] += 1

    def press(self, action: Jog | str, now: float) -> bool:
        """False when there is nothing to move (no feedback yet, paused, e-stopped)."""
        with self._lock:
            if self.jogger is None or self._paused or self.estopped:
                return False
            self.jogger.press(action, now)
            return True

    def set_twist(self, twist: np.ndarray, now: float, hold_s: float) -> bool:
        with self._lock:
            if self.jogger is None or self._paused or self.estopped:
                return False
            self.jogger.set_twist(twist, now, hold_s)
            return True

    # ---- the loop
    def step(self, now: float) -> np.ndarray | None:
        """The 14-D command to publish now, or None: publish nothing."""
        with self._lock:
            if self.estopped:
                return None
            if self.stale_parts(now):
                if self.jogger is not None and not self._paused:
                    self._paused = True
                    self.counts["feedback_lost"] += 1
                return None
            if self.jogger is not None and self._paused:
                if np.abs(self._fb[_ARMS] - self.jogger.q[_ARMS]).max() > self.resync_tolerance:
                    self.active = self.jogger.active
                    self.jogger = None
                    self.counts["resynced"] += 1
                else:
                    self.jogger.halt()  # the robot stood still: restart from rest
                self._paused = False
            try:
                if self.jogger is None:
                    self.jogger = CartesianJogger(
                        self._fb.copy(), self.config, active=self.active, kinematics=self.kin, ready=self._ready
                    )
                return self.jogger.step(now)
            except Exception as e:  # a bug, not input: stop commanding, say so, keep the console alive
                self.counts["internal_errors"] += 1
                self.last_error = f"{type(e).__name__}: {e}"
                self._paused = True
                self.jogger = None
                return None

    def status(self, now: float) -> TeleopStatus | None:
        with self._lock:
            return self.jogger.status(now) if self.jogger is not None else None
