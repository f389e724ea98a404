"""Finite-difference checks of a command stream sampled every `dt` (tests and benchmarks)."""

from __future__ import annotations

import numpy as np

from .envelope import KinematicLimits


def finite_differences(q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Backward differences of a T x J command stream: velocity, acceleration, jerk."""
    q = np.asarray(q, dtype=float)
    v = np.diff(q, axis=0) / dt
    a = np.diff(q, n=2, axis=0) / dt**2
    j = np.diff(q, n=3, axis=0) / dt**3
    return v, a, j


def limit_ratios(q: np.ndarray, dt: float, limits: KinematicLimits) -> dict[str, float]:
    """Peak |v|, |a|, |j| of the stream as a fraction of the limits (1.0 = exactly at a limit)."""
    v, a, j = finite_differences(q, dt)
    out = {}
    for name, d, lim in (
        ("velocity", v, limits.max_velocity),
        ("acceleration", a, limits.max_acceleration),
        ("jerk", j, limits.max_jerk),
    ):
        out[name] = float(np.max(np.abs(d) / lim)) if len(d) else 0.0
    return out


def count_violations(
    q: np.ndarray, dt: float, limits: KinematicLimits, lower: np.ndarray, upper: np.ndarray, rel_tol: float = 1e-6
) -> int:
    """Cycles in which any joint leaves [lower, upper] or exceeds a v/a/j limit by more than rel_tol."""
    q = np.asarray(q, dtype=float)
    v, a, j = finite_differences(q, dt)
    bad = np.zeros(len(q), dtype=bool)
    bad |= np.any((q < lower - 1e-9) | (q > upper + 1e-9), axis=1)
    bad[1:] |= np.any(np.abs(v) > limits.max_velocity * (1 + rel_tol), axis=1)
    bad[2:] |= np.any(np.abs(a) > limits.max_acceleration * (1 + rel_tol), axis=1)
    bad[3:] |= np.any(np.abs(j) > limits.max_jerk * (1 + rel_tol), axis=1)
    return int(bad.sum())
