"""Where a jerk-limited stop ends up: the span of positions the fastest stop from (p, v, a) sweeps.

The fastest stop to (v, a) = (0, 0) under |a| <= A, |j| <= J (what Ruckig's velocity interface
computes with a zero target) is, in the frame where the stop ends moving forward:
jerk -J down to -a_p, hold -A if a_p reached A, jerk +J back to 0, with
a_p^2 = a0^2 / 2 + J v0. Ruckig's own position_extrema are wrong for velocity-interface
trajectories (they include 0), so the streamer uses this closed form instead. Scalar Python per
DoF: for 14 values it is ~3x faster than the same in numpy, and it runs every control cycle.
"""

from __future__ import annotations

import math

import numpy as np


def _stop_phases(v: float, a: float, A: float, J: float) -> tuple[float, float, float, list[tuple[float, float]]]:
    """(direction s, v, a in the mirrored frame, [(jerk, duration)] of the fastest stop)."""
    a = min(max(a, -A), A)
    s = -1.0 if v + a * abs(a) / (2 * J) < 0 else 1.0  # the stop ends moving in direction s
    v *= s
    a *= s
    ap = max(math.sqrt(max(a * a / 2 + J * v, 0.0)), -a)  # peak deceleration before the limit
    t1 = max((a + min(ap, A)) / J, 0.0)
    a1 = a - J * t1
    v1 = v + a * t1 - J * t1 * t1 / 2
    t2 = max(v1 / A - A / (2 * J), 0.0) if ap > A else 0.0
    t3 = max(-a1 / J, 0.0)
    return s, v, a, [(-J, t1), (0.0, t2), (J, t3)]


def stop_step(v: float, a: float, A: float, J: float, dt: float) -> tuple[float, float, float]:
    """(position change, velocity, acceleration) after dt along the fastest stop; at rest after it."""
    s, v, a, phases = _stop_phases(v, a, A, J)
    x, left = 0.0, dt
    for j, t in phases:
        t = min(t, left)
        x += v * t + a * t * t / 2 + j * t**3 / 6
        v += a * t + j * t * t / 2
        a += j * t
        left -= t
        if left <= 0:
            break
    if left > 0:  # stopped within dt: remove the round-off residue
        v = a = 0.0
    return s * x, s * v, s * a


def stop_offsets(v: float, a: float, A: float, J: float) -> tuple[float, float]:
    """(lowest, highest) position offset reached over the fastest stop from velocity v, acceleration a."""
    a = min(max(a, -A), A)
    s = -1.0 if v + a * abs(a) / (2 * J) < 0 else 1.0  # the stop ends moving in direction s
    v *= s
    a *= s
    ap = max(math.sqrt(max(a * a / 2 + J * v, 0.0)), -a)  # peak deceleration before the limit
    t = max((a + min(ap, A)) / J, 0.0)  # jerk -J
    x = v * t + a * t * t / 2 - J * t**3 / 6
    vv = v + a * t - J * t * t / 2
    aa = a - J * t
    if ap > A:  # constant -A
        t = max(vv / A - A / (2 * J), 0.0)
        x += vv * t + aa * t * t / 2
        vv += aa * t
    t = max(-aa / J, 0.0)  # jerk +J back to zero acceleration
    x += vv * t + aa * t * t / 2 + J * t**3 / 6
    lo, hi = min(0.0, x), max(0.0, x)
    if v < 0:  # moving backwards first: the turning point is the other extreme
        t = max((a - math.sqrt(max(a * a + 2 * J * v, 0.0))) / J, 0.0)
        lo = min(lo, v * t + a * t * t / 2 - J * t**3 / 6)
    return (lo, hi) if s > 0 else (-hi, -lo)


def stop_span(
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    max_acceleration: np.ndarray,
    max_jerk: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per DoF (min, max) position over the fastest stop from the given state."""
    p = np.asarray(position, dtype=float)
    lo, hi = np.empty(p.size), np.empty(p.size)
    rows = zip(
        np.ravel(velocity).tolist(),
        np.ravel(acceleration).tolist(),
        np.ravel(max_acceleration).tolist(),
        np.ravel(max_jerk).tolist(),
        strict=True,
    )
    for i, (v, a, A, J) in enumerate(rows):
        lo[i], hi[i] = stop_offsets(v, a, A, J)
    return p + lo, p + hi
