"""Dwelled task success: the object must come to REST in the target, released, for `dwell_s`.

A per-step predicate ("the cube's centre is inside the bowl") is true for a cube thrown through
the bowl, sliding over it, or still held in it by a closed gripper. `SuccessMonitor` turns the
instantaneous state into the outcome that matters: success once, continuously for `dwell_s` of
sim time, the object was inside the target, slower than `rest_speed`, the task arm's gripper was
open (measured position >= `gripper_open_min`) and no robot geom touched the object.

    mon = SuccessMonitor()
    mon.update(t, inside=..., speed=..., gripper=..., touching=...)  # every physics step
    mon.success      # condition held for the last >= dwell_s
    mon.achieved     # it did at some point since the last reset (latched)

Time is whatever the caller feeds (sim seconds); no clock is read here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Gripper (vendor units, 0 closed .. 100 open, per-finger travel linear in g, pads meet at 0): the
# sim reads 39.4 with the 4 cm cube pinched (benchmarks/grasp_detection.py), so >= 50 means each
# pad is >= 5 mm clear of the cube's faces: released, not held.
GRIPPER_RELEASED = 50.0


@dataclass(frozen=True)
class SuccessConfig:
    dwell_s: float = 0.5  # sim seconds the whole condition must hold without a break
    rest_speed: float = 0.05  # m/s, linear speed of the object below which it is at rest
    gripper_open_min: float = GRIPPER_RELEASED  # task arm's measured gripper, 0..100

    def __post_init__(self) -> None:
        if not (self.dwell_s >= 0 and math.isfinite(self.dwell_s)):
            raise ValueError(f"dwell_s={self.dwell_s}: use a finite value >= 0 (seconds of sim time)")
        if not self.rest_speed > 0:
            raise ValueError(f"rest_speed={self.rest_speed}: use a speed > 0 (m/s)")
        if not 0.0 <= self.gripper_open_min <= 100.0:
            raise ValueError(f"gripper_open_min={self.gripper_open_min}: use 0..100 (vendor gripper units)")


class SuccessMonitor:
    def __init__(self, config: SuccessConfig = SuccessConfig()) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        self._since: float | None = None  # start of the current unbroken run of the condition
        self._last_t: float | None = None
        self.success = False
        self.achieved = False
        self.first_success_time: float | None = None

    def condition(self, inside: bool, speed: float, gripper: float, touching: bool) -> bool:
        """The instantaneous part: all four must hold at one instant. NaN speed/gripper fail."""
        c = self.config
        return bool(inside) and not touching and speed < c.rest_speed and gripper >= c.gripper_open_min

    def update(self, t: float, inside: bool, speed: float, gripper: float, touching: bool) -> bool:
        """Feed one sample at sim time `t`; returns `success` (condition held for >= dwell_s)."""
        if self._last_t is not None and t < self._last_t:
            raise ValueError(
                f"SuccessMonitor: time went back from {self._last_t} to {t}; call reset() on a new episode"
            )
        self._last_t = t
        if self.condition(inside, speed, gripper, touching):
            if self._since is None:
                self._since = t
            # 1e-9: sample times are sums of float timesteps (0.5 s of 0.002 s steps lands a hair short)
            self.success = t - self._since >= self.config.dwell_s - 1e-9
        else:
            self._since, self.success = None, False
        if self.success and not self.achieved:
            self.achieved, self.first_success_time = True, t
        return self.success

    @property
    def held_s(self) -> float:
        """How long the condition has held so far (0 when it does not hold now)."""
        return 0.0 if self._since is None or self._last_t is None else self._last_t - self._since


__all__ = ["GRIPPER_RELEASED", "SuccessConfig", "SuccessMonitor"]
