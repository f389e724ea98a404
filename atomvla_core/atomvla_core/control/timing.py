"""CycleTiming: rolling statistics of the control loop's period and compute time."""

from __future__ import annotations

from collections import deque

import numpy as np


class CycleTiming:
    def __init__(self, window: int = 1000) -> None:
        self.periods: deque[float] = deque(maxlen=window)
        self.computes: deque[float] = deque(maxlen=window)
        self._last: float | None = None
        self.cycles = 0

    def record(self, start: float, compute: float) -> None:
        """`start`: the time the cycle began on the loop's own clock (s; the node clock, i.e. sim
        time on use_sim_time, so the period is the one the robot sees); `compute`: wall seconds
        spent in it."""
        if self._last is not None:
            self.periods.append(start - self._last)
        self._last = start
        self.computes.append(compute)
        self.cycles += 1

    def summary(self) -> dict[str, float]:
        """Means and p99 in milliseconds (period) and microseconds (compute); NaN before data."""
        p = np.asarray(self.periods) if self.periods else np.array([np.nan])
        c = np.asarray(self.computes) if self.computes else np.array([np.nan])
        return {
            "period_mean_ms": float(np.mean(p) * 1e3),
            "period_p99_ms": float(np.percentile(p, 99) * 1e3),
            "period_max_ms": float(np.max(p) * 1e3),
            "compute_mean_us": float(np.mean(c) * 1e6),
            "compute_p99_us": float(np.percentile(c, 99) * 1e6),
        }
