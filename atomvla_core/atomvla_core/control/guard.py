"""TrackingGuard: the robot not following its command (collision, blocked joint, dead driver)."""

from __future__ import annotations

import numpy as np


class TrackingGuard:
    """Trips after `cycles` consecutive cycles with |feedback - command| > threshold on a masked joint.

    Grippers are left out by the streamer: a gripper closed on an object legitimately stays open
    further than commanded.

    Sizing of the defaults (SafetyConfig: 0.25 rad for 10 cycles, i.e. 0.1 s at 100 Hz): the
    error seen here is feedback minus command, i.e. the joint servo's lag, not the streamer's
    tracking of the chunk (the command itself is within ~1e-4 rad of a smooth chunk, see
    benchmarks/streamer.py). The sim's shoulder joints (the slowest) lag their command by
    ~0.014 rad at 0.75 rad/s (the expert's speed) and ~0.035 rad at 1.5 rad/s (the velocity
    limit), as measured for commit e6f10c2; before that commit they saturated at 0.54 rad/s and
    lagged up to 0.23 rad, leaving 0.02 rad of margin. Margin now: 0.25 - 0.035 = 0.215 rad,
    ~7x the worst lag at the velocity limit; a blocked joint still trips within ~0.27 s at
    1.5 rad/s (0.17 s to 0.25 rad, then 10 cycles). Do not lower the threshold below 0.25 rad without re-measuring the robot's lag.
    """

    def __init__(self, threshold: float, cycles: int, mask: np.ndarray) -> None:
        self.threshold = float(threshold)
        self.cycles = int(cycles)
        self.mask = np.asarray(mask, dtype=bool)
        self.count = 0
        self.worst_error = 0.0  # largest masked error seen since the last reset
        self.last_error = 0.0
        self.ignored = 0  # feedback samples with NaN/inf or the wrong size

    @property
    def enabled(self) -> bool:
        return self.threshold > 0

    def update(self, feedback: np.ndarray, command: np.ndarray) -> bool:
        """Feed one cycle; True when the guard trips (it stays tripped until reset())."""
        fb = np.asarray(feedback, dtype=float)
        if fb.shape != command.shape or not np.all(np.isfinite(fb[self.mask])):
            self.ignored += 1
            return self.count >= self.cycles
        err = float(np.max(np.abs(fb - command)[self.mask])) if self.mask.any() else 0.0
        self.last_error = err
        self.worst_error = max(self.worst_error, err)
        if not self.enabled:
            return False
        self.count = self.count + 1 if err > self.threshold else 0
        return self.count >= self.cycles

    def reset(self) -> None:
        self.count = 0
        self.worst_error = 0.0
