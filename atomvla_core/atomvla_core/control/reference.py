"""SmoothReference and ChunkBlend: the C2 motion the streamer's Ruckig aims at.

SmoothReference turns one validated chunk (ChunkReference: its steps at absolute times) into a
state (position, velocity, acceleration) at any time:
  - between the steps of the `smooth` joints (the arm): the natural cubic spline through them
    (C2; through samples of a smooth motion it errs O(dt^4) where straight segments err
    O(dt^2) between the steps, and its acceleration is the feed-forward Ruckig needs to stay on
    a curve instead of cutting it); other joints (grippers, whose 0<->100 steps a spline would
    ring on): the straight segments, zero acceleration;
  - past the last step: the motion of the smoothed joints carries on (the others stop there). The end velocity fades to zero over `coast`
    seconds (smoothstep: acceleration continuous, zero at both ends of the coast), so the
    reference comes to rest v_end * coast / 2 beyond the last step. A chunk end is not a stop:
    when the next chunk is late the command keeps moving instead of braking towards the last
    step and surging when that chunk arrives. coast = 0 is the old behaviour (rest on the last step);
  - before the first step: the first step, at rest.

ChunkBlend hands one reference over to the next without a jump in the target: at a switch the
difference of the two states (old minus new, position, velocity and acceleration) at the first
time the new target is used decays to zero over `duration` seconds along the quintic that
starts with exactly that difference and ends at rest (C2). Chunks that agree switch with a zero
difference (nothing changes); chunks that disagree are averaged over the blend instead of
stepping from one opinion to the next.
"""

from __future__ import annotations

import numpy as np

from .chunk import ChunkReference

State = tuple[np.ndarray, np.ndarray, np.ndarray]


KNOT_SPACING = 0.4  # s between the interior knots of the fitted spline (chunks longer than 2 knots)


def _basis(
    t: float | np.ndarray, knots: np.ndarray, degree: int, scale: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truncated-power basis [1, x, .., x^d, (x - k)_+^3 ...] (x = t / scale) and its 1st and 2nd time derivatives."""
    x = np.atleast_1d(np.asarray(t, dtype=float)) / scale
    n = len(x)
    cols, d1, d2 = [np.ones(n)], [np.zeros(n)], [np.zeros(n)]
    for k in range(1, degree + 1):
        cols.append(x**k)
        d1.append(k * x ** (k - 1))
        d2.append(k * (k - 1) * x ** (k - 2) if k >= 2 else np.zeros(n))
    for kn in knots / scale:
        r = np.maximum(x - kn, 0.0)
        cols.append(r**3)
        d1.append(3 * r**2)
        d2.append(6 * r)
    return np.stack(cols, 1), np.stack(d1, 1) / scale, np.stack(d2, 1) / scale**2


def _basis_at(t: float, knots_scaled: np.ndarray, degree: int, scale: float) -> np.ndarray:
    """The rows of _basis at one time t, as a (3, columns) array: value, 1st, 2nd time derivative.
    (The streamer evaluates its reference three times a cycle: this skips _basis's generic
    array assembly, which was a third of a control cycle's CPU.)"""
    x = float(t) / scale
    out = np.zeros((3, degree + 1 + len(knots_scaled)))
    pw = [x**k for k in range(degree + 1)]
    for k in range(degree + 1):
        out[0, k] = pw[k]
        if k >= 1:
            out[1, k] = k * pw[k - 1]
        if k >= 2:
            out[2, k] = k * (k - 1) * pw[k - 2]
    if len(knots_scaled):
        r = np.maximum(x - knots_scaled, 0.0)
        c = degree + 1
        out[0, c:] = r * r * r
        out[1, c:] = 3.0 * r * r
        out[2, c:] = 6.0 * r
    out[1] /= scale
    out[2] /= scale * scale
    return out


class SmoothReference:
    def __init__(self, ref: ChunkReference, smooth: np.ndarray, coast: float = 0.0) -> None:
        self.chunk = ref
        q, t = ref.positions, ref.times
        self.t0, self.t_end = float(t[0]), float(t[-1])
        self.coast = max(float(coast), 0.0)
        self._q, self._t = q, t
        self._smooth = np.asarray(smooth, dtype=bool)
        # Least-squares cubic spline through the smoothed joints' steps, time relative to the
        # first step: one cubic for a policy-sized chunk, interior knots every KNOT_SPACING s
        # for longer ones; fewer than 4 steps: the polynomial through them.
        n = len(t)
        span = self.t_end - self.t0
        self._scale = max(span, 1e-6)
        self._degree = min(3, n - 1)
        k = int(span / KNOT_SPACING) if n >= 8 else 0
        self._knots = np.linspace(0.0, span, k + 1)[1:-1] if k >= 2 else np.zeros(0)
        if n - 1 < self._degree + len(self._knots):  # never more unknowns than steps
            self._knots = np.zeros(0)
        basis, _, _ = _basis(t - self.t0, self._knots, self._degree, self._scale)
        self._coef = np.linalg.lstsq(basis, q[:, self._smooth], rcond=None)[0]
        self._knots_scaled = self._knots / self._scale
        p, v, a = self._inside(self.t_end)
        v[~self._smooth] = 0.0  # grippers (set points, not motions) stop on their last step
        self.end_state = p, v, a
        self.rest = p + self.coast * (0.5 * v + a * self.coast / 12.0)  # where the coast comes to rest

    def _inside(self, t: float) -> State:
        q, times = self._q, self._t
        i = min(max(int(np.searchsorted(times, t, side="right")) - 1, 0), len(times) - 2) if len(times) > 1 else 0
        if len(times) > 1:  # straight segments (the joints not smoothed)
            vel = (q[i + 1] - q[i]) / (times[i + 1] - times[i])
            p = q[i] + (t - times[i]) * vel
        else:
            p, vel = q[0].copy(), np.zeros(q.shape[1])
        v, a = vel.copy(), np.zeros(q.shape[1])
        m = self._smooth
        if m.any():
            pva = _basis_at(t - self.t0, self._knots_scaled, self._degree, self._scale) @ self._coef
            p[m], v[m], a[m] = pva[0], pva[1], pva[2]
        return p, v, a

    def state(self, t: float) -> State:
        """(position, velocity, acceleration) at absolute time t (new arrays)."""
        z = np.zeros(self._q.shape[1])
        if t <= self.t0:
            p, _, _ = self._inside(self.t0)
            return p, z, z.copy()
        if t < self.t_end:
            return self._inside(t)
        tau, T = t - self.t_end, self.coast
        if tau >= T:
            return self.rest.copy(), z, z.copy()
        # Coast: the velocity goes from the end state's (v, a) to rest along a cubic Hermite.
        p, v, a = self.end_state
        x = tau / T
        x2, x3, x4 = x * x, x**3, x**4
        return (
            p + T * (v * (x - x3 + 0.5 * x4) + a * T * (0.5 * x2 - 2.0 * x3 / 3.0 + 0.25 * x4)),
            v * (1 - 3 * x2 + 2 * x3) + a * T * (x - 2 * x2 + x3),
            v * (-6 * x + 6 * x2) / T + a * (1 - 4 * x + 3 * x2),
        )


class ChunkBlend:
    """A C2 offset that fades from (dp, dv, da) at `start` to zero at `start + duration`."""

    def __init__(self, start: float, duration: float, offset: State) -> None:
        self.start, self.duration = float(start), float(duration)
        self.dp, self.dv, self.da = (np.asarray(x, dtype=float) for x in offset)

    def done(self, t: float) -> bool:
        return t >= self.start + self.duration

    def offset(self, t: float) -> State:
        T = self.duration
        x = min(max((t - self.start) / T, 0.0), 1.0)
        x2, x3 = x * x, x * x * x
        # Quintic Hermite basis for the start value, slope and curvature (all zero at x = 1).
        h0 = 1 - 10 * x3 + 15 * x3 * x - 6 * x3 * x2
        h1 = x - 6 * x3 + 8 * x3 * x - 3 * x3 * x2
        h2 = 0.5 * (x2 - 3 * x3 + 3 * x3 * x - x3 * x2)
        d0 = -30 * x2 + 60 * x3 - 30 * x3 * x
        d1 = 1 - 18 * x2 + 32 * x3 - 15 * x3 * x
        d2 = 0.5 * (2 * x - 9 * x2 + 12 * x3 - 5 * x3 * x)
        dd0 = -60 * x + 180 * x2 - 120 * x3
        dd1 = -36 * x + 96 * x2 - 60 * x3
        dd2 = 0.5 * (2 - 18 * x + 36 * x2 - 20 * x3)
        dp, dv, da = self.dp, self.dv * T, self.da * T * T
        return (
            dp * h0 + dv * h1 + da * h2,
            (dp * d0 + dv * d1 + da * d2) / T,
            (dp * dd0 + dv * dd1 + da * dd2) / (T * T),
        )
