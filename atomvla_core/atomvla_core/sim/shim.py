"""Logic of the hardware shim (atomvla_ros.sim_robot_node), kept here so it is tested without ROS:
vendor command checks, warning throttling, wall-clock pacing of the physics and periodic
schedules. Every clock is passed in (seconds), so tests drive them with synthetic time.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from atomvla_core.robot import ARM_DOF, JointLimits, Side, arm_slice
from atomvla_core.robot.spec import GRIPPER_CLOSED, GRIPPER_OPEN

# Reasons a vendor command is refused (the suffix of the /diagnostics counter keys).
WRONG_LENGTH, NOT_FINITE, OUT_OF_RANGE = "wrong_length", "not_finite", "out_of_range"


class CommandRejected(ValueError):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def check_arm_command(
    side: Side, positions: list[float] | np.ndarray, limits: JointLimits, tol: float = 1e-6
) -> np.ndarray:
    """A /motion_target/target_joint_state_arm_<side> position list -> 6 targets, or CommandRejected."""
    q = np.asarray(positions, dtype=float).ravel()
    if q.shape != (ARM_DOF,):
        raise CommandRejected(WRONG_LENGTH, f"{side} arm command needs {ARM_DOF} positions, got {q.size}")
    if not np.all(np.isfinite(q)):
        raise CommandRejected(NOT_FINITE, f"{side} arm command has non-finite values {q.tolist()}")
    lo, hi = limits.lower[arm_slice(side)], limits.upper[arm_slice(side)]
    bad = np.flatnonzero((q < lo - tol) | (q > hi + tol))
    if bad.size:
        j = int(bad[0])
        raise CommandRejected(
            OUT_OF_RANGE, f"{side}_arm_joint{j + 1} = {q[j]:.4f} rad outside [{lo[j]:.4f}, {hi[j]:.4f}]"
        )
    return np.clip(q, lo, hi)


def check_gripper_command(side: Side, positions: list[float] | np.ndarray) -> float:
    """A /motion_target/target_position_gripper_<side> position list ([g], 0..100) -> g."""
    g = np.asarray(positions, dtype=float).ravel()
    if g.shape != (1,):
        raise CommandRejected(WRONG_LENGTH, f"{side} gripper command needs position=[g], got {g.size} values")
    if not math.isfinite(g[0]):
        raise CommandRejected(NOT_FINITE, f"{side} gripper command {g[0]} is not finite")
    if not (GRIPPER_CLOSED <= g[0] <= GRIPPER_OPEN):
        raise CommandRejected(OUT_OF_RANGE, f"{side} gripper command {g[0]:.3f} outside [0, 100] (0 closed, 100 open)")
    return float(g[0])


@dataclass
class WarnThrottle:
    """At most one warning per key every `period_s`; counts what it swallowed."""

    period_s: float = 1.0
    _last: dict[str, float] = field(default_factory=dict)
    suppressed: Counter = field(default_factory=Counter)

    def should_warn(self, key: str, now: float) -> bool:
        last = self._last.get(key)
        if last is not None and now - last < self.period_s:
            self.suppressed[key] += 1
            return False
        self._last[key] = now
        return True


class PhysicsPacer:
    """How many physics steps are due at wall time `now` so that sim time = rtf * wall time.

    If the simulator falls more than `max_lag_s` (wall) behind, the backlog is dropped and counted
    in `overruns` rather than run in a burst that would stall feedback further.
    """

    def __init__(self, timestep: float, real_time_factor: float = 1.0, max_lag_s: float = 0.05) -> None:
        if real_time_factor <= 0:
            raise ValueError(f"real_time_factor must be > 0, got {real_time_factor}")
        self.timestep = timestep
        self.rtf = real_time_factor
        self.max_lag_s = max_lag_s
        self._wall0: float | None = None
        self._steps0 = 0
        self.overruns = 0
        self.dropped_steps = 0

    def start(self, now: float, steps_done: int = 0) -> None:
        self._wall0, self._steps0 = now, steps_done

    def steps_due(self, now: float, steps_done: int) -> int:
        if self._wall0 is None:
            self.start(now, steps_done)
        target = self._steps0 + int((now - self._wall0) * self.rtf / self.timestep + 1e-9)
        due = target - steps_done
        max_due = max(1, int(self.max_lag_s * self.rtf / self.timestep))
        if due > max_due:
            self.overruns += 1
            self.dropped_steps += due - max_due
            self.start(now - max_due * self.timestep / self.rtf, steps_done)  # re-anchor: keep max_due
            due = max_due
        return max(0, due)

    def wall_time_of_step(self, step: int) -> float:
        """Wall time at which physics step number `step` becomes due."""
        assert self._wall0 is not None, "call start() first"
        return self._wall0 + (step - self._steps0) * self.timestep / self.rtf


class SimClock:
    """The shim's /clock: epoch + (physics steps ever taken) x timestep, monotonic across resets.

    With it every node runs on the simulated robot's time (use_sim_time): a machine too slow to
    keep real time slows the world down for the whole stack instead of letting wall-clock
    timestamps run ahead of the physics. Published every `publish_every` physics steps, so the
    control timers (10 ms at 100 Hz) land exactly on clock ticks.
    """

    def __init__(self, timestep: float, epoch: float, rate_hz: float) -> None:
        if rate_hz <= 0:
            raise ValueError(f"clock_rate_hz must be > 0, got {rate_hz}")
        every = 1.0 / (rate_hz * timestep)
        if abs(every - round(every)) > 1e-6 or round(every) < 1:
            raise ValueError(
                f"clock_rate_hz {rate_hz:g} must divide the physics rate {1 / timestep:g} Hz "
                "(the clock ticks on physics steps)"
            )
        self.timestep, self.epoch, self.publish_every = timestep, float(epoch), int(round(every))
        self.steps = 0

    @property
    def now(self) -> float:
        return self.epoch + self.steps * self.timestep

    def advance(self) -> bool:
        """One physics step taken; True when the clock is to be published."""
        self.steps += 1
        return self.steps % self.publish_every == 0


class Periodic:
    """Fires at most once per period of (sim) time; a late call fires once and skips the missed
    ticks. A rate <= 0 never fires."""

    def __init__(self, rate_hz: float, start: float = 0.0) -> None:
        self.period = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self._next = start if rate_hz > 0 else math.inf

    def due(self, t: float) -> bool:
        if t + 1e-9 < self._next:
            return False
        self._next += self.period
        if self._next <= t:  # fell behind by more than a period: realign, do not burst
            self._next = t + self.period
        return True

    def reset(self, start: float = 0.0) -> None:
        self._next = start if math.isfinite(self.period) else math.inf


class RateMeter:
    """Events per second over a sliding window of `window_s`."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self._t: deque[float] = deque()
        self.count = 0

    def tick(self, now: float) -> None:
        self._t.append(now)
        self.count += 1
        self._trim(now)

    def rate(self, now: float) -> float:
        self._trim(now)
        if len(self._t) < 2:
            return 0.0
        span = max(now - self._t[0], 1e-9)
        return (len(self._t) - 1) / span if span < self.window_s else len(self._t) / self.window_s

    def _trim(self, now: float) -> None:
        while self._t and self._t[0] < now - self.window_s:
            self._t.popleft()


class LatestSlot:
    """A one-item mailbox between threads: `put` replaces what is waiting (a stale camera frame
    is worth nothing) and reports whether it did; `take` waits for an item or `close`."""

    def __init__(self) -> None:
        import threading

        self._cv = threading.Condition()
        self._item: object | None = None
        self._closed = False
        self.replaced = 0

    def put(self, item: object) -> bool:
        with self._cv:
            dropped = self._item is not None
            self.replaced += dropped
            self._item = item
            self._cv.notify()
            return dropped

    def take(self, timeout: float | None = None) -> object | None:
        """The waiting item, or None after `timeout` s or once closed."""
        with self._cv:
            if self._item is None and not self._closed:
                self._cv.wait(timeout)
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed
