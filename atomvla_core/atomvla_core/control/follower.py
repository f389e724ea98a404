"""RuckigFollower: the commanded 14-D state (p, v, a), advanced one control period per call.

Community Ruckig, one target per cycle (intermediate waypoints need Ruckig's cloud service and
are not used). Each joint has its own 1-DoF Ruckig, asked to reach its target state in
`duration` (Ruckig's minimum_duration): exactly on time when it can, as fast as its limits allow
when it cannot, and a joint that lags never stretches the timing of the others (Ruckig's
multi-DoF synchronisation would; per-DoF "no synchronisation" ignores minimum_duration).

Invariant kept every cycle: from the commanded state, the fastest jerk-limited stop (closed form
in stopping.py) stays inside the position limits. A planned step whose state would break it
(Ruckig aims at the target and may overshoot), and every Ruckig error result or exception, is
replaced for that joint by one step of that stop. Both are jerk-limited continuations of the
same (p, v, a), so the command stays C2 with bounded jerk whichever is taken, and the sampled
command's finite-difference velocity, acceleration and jerk stay within the limits.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

from .envelope import KinematicLimits
from .stopping import stop_span, stop_step

_OK = (Result.Working, Result.Finished)
_TOL = 1e-9  # position slack for the stop check (closed form vs Ruckig agree to ~1e-12)
_NUDGE = 1.0 - 1e-9
FINE_POLE = 15.0  # rad/s: the fine tracker's triple pole (time constant ~67 ms)
FINE_ENTRY = 0.5  # a joint joins the fine tracker when its feedback needs <= this x its jerk limit

State = tuple[np.ndarray, np.ndarray, np.ndarray]


def reachable_speed(distance: np.ndarray, u: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Highest speed reachable over `distance` accelerating from speed u >= 0 (zero acceleration).

    Speeding up from u to v under |a| <= A, |j| <= J covers (u + v) sqrt((v - u) / J) while
    v - u < A^2/J (the acceleration never reaches A) and (v^2 - u^2)/(2A) + (u + v) A/(2J) beyond;
    this inverts that distance (closed form above the threshold, Newton steps below it).
    """
    dv_thr = A * A / J
    d_thr = (2 * u + dv_thr) * np.sqrt(dv_thr / J)
    trap = 0.5 * (-dv_thr + np.sqrt(dv_thr**2 + 4 * (u * u - u * dv_thr + 2 * A * distance)))
    # Below the threshold: f(v) = (u + v)^2 (v - u) - d^2 J = 0; f is increasing and convex for
    # v >= u, so Newton from above the root converges monotonically.
    c = distance * distance * J
    # Start above the root: (u + v)^2 (v - u) >= (v - u)^3 and >= 4 u^2 (v - u).
    by_u = np.divide(c, 4 * u * u, out=np.full_like(c, np.inf), where=u > 1e-9)
    v = u + np.minimum(np.minimum(dv_thr, np.cbrt(c)), by_u)
    for _ in range(6):
        f = (u + v) ** 2 * (v - u) - c
        df = 2 * (u + v) * (v - u) + (u + v) ** 2
        v = np.maximum(v - f / np.maximum(df, 1e-300), u)
    out: np.ndarray = np.where(distance >= d_thr, trap, v)
    return out


class _Joint:
    """One joint's Ruckig instance (position interface)."""

    __slots__ = ("otg", "inp", "out", "target")

    def __init__(self, period: float) -> None:
        self.otg, self.inp, self.out = Ruckig(1, period), InputParameter(1), OutputParameter(1)
        self.target: tuple[float, float, float] | None = None  # (p, v, a) of the current plan


class RuckigFollower:
    def __init__(self, position: np.ndarray, period: float, lower: np.ndarray, upper: np.ndarray) -> None:
        p = np.asarray(position, dtype=float)
        n = p.size
        self.period = float(period)
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.p, self.v, self.a = p.copy(), np.zeros(n), np.zeros(n)
        self.counters: Counter[str] = Counter()  # ruckig_<result>, ruckig_retried, stop_steps, hard_clips
        self._joints = [_Joint(period) for _ in range(n)]
        self._joint_limits: KinematicLimits | None = None
        self._stop, self._stop_in, self._stop_out = Ruckig(n, period), InputParameter(n), OutputParameter(n)
        self._stop_in.control_interface = ControlInterface.Velocity
        self._stop_in.synchronization = Synchronization.No
        self._stop_in.target_velocity = [0.0] * n
        self._stop_in.target_acceleration = [0.0] * n
        self._stop_limits: KinematicLimits | None = None
        self._fine = np.zeros(n, dtype=bool)  # joints on the fine tracker last cycle

    # ---- public
    def set_period(self, dt: float) -> None:
        """Length of the next step(s) in seconds (the streamer passes the measured cycle time)."""
        if dt != self.period:
            self.period = float(dt)
            for jt in self._joints:
                jt.otg.delta_time = self.period
            self._stop.delta_time = self.period

    def track(
        self,
        target_position: np.ndarray,
        target_velocity: np.ndarray,
        limits: KinematicLimits,
        duration: float = 0.0,
        target_acceleration: np.ndarray | None = None,
        reference: tuple[State, State] | None = None,
    ) -> np.ndarray:
        """One period towards the target state, reached in >= `duration` s; returns the new position.

        Target velocities are clipped to the velocity limit, target accelerations (feed-forward of
        a curved reference; zero when not given) to the acceleration limit and to what the
        velocity limit leaves (|v| + a^2/(2J) <= V when a speeds the joint up); positions must
        already be inside the envelope (SafetyEnvelope.reachable_target). Whatever Ruckig refuses
        ends in a stop step.

        `reference`: the reference's state at the time of the current command and at the end of
        this step. A joint close to it (and a reference inside the limits) follows it with the
        fine tracker (_fine_step: feed-forward jerk plus state feedback, jerk-limited) instead of
        Ruckig: Ruckig re-planned every cycle towards a moving target with a minimum duration
        picks profiles that defer the motion (a steady lag of ~0.003 rad on a 0.3 rad/s curve).
        Ruckig still catches up from far away and takes over whenever the fine step would leave
        the limits.
        """
        n = self.p.size
        V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
        tv = np.minimum(np.maximum(target_velocity, -V), V)
        tv, capped = self._forward_reachable(target_position, tv, limits)
        if target_acceleration is None:
            ta = np.zeros(n)
        else:
            ta = np.minimum(np.maximum(np.asarray(target_acceleration, dtype=float), -A), A)
            ta[capped] = 0.0  # a target slowed to what is reachable: no curvature of the original
            # Speeding up (a along v) from |v| ends at |v| + a^2/(2J): keep that inside V.
            speeding = ta * tv > 0
            if speeding.any():
                room = np.sqrt(2.0 * J * np.maximum(V - np.abs(tv), 0.0))
                ta = np.where(speeding, np.sign(ta) * np.minimum(np.abs(ta), room), ta)
        self._set_joint_limits(limits)
        # Python lists: crossing into Ruckig from lists is several times cheaper than from numpy.
        pl, vl, al = self.p.tolist(), self.v.tolist(), self.a.tolist()
        tpl, tvl, tal = np.asarray(target_position, dtype=float).tolist(), tv.tolist(), ta.tolist()
        min_duration = duration if duration > 0 else None
        new_p, new_v, new_a = [0.0] * n, [0.0] * n, [0.0] * n
        ok = np.ones(n, dtype=bool)
        fine = np.zeros(n, dtype=bool)
        if reference is not None:
            fine, fine_state = self._fine_step(reference, limits)
            if fine.any():
                self.counters["fine_steps"] += int(fine.sum())
        if fine.any():
            new_p, new_v, new_a = (x.tolist() for x in fine_state)  # Ruckig's joints overwrite theirs below
        joints = self._joints
        for j in np.flatnonzero(fine).tolist():
            joints[j].target = None  # Ruckig re-plans when it takes this joint over again
        for j in np.flatnonzero(~fine).tolist():
            jt = joints[j]
            inp, out = jt.inp, jt.out
            inp.current_position, inp.current_velocity = [pl[j]], [vl[j]]
            # A joint whose target state did not change keeps its plan's deadline (Ruckig only
            # re-plans a changed input), so it arrives when planned instead of chasing a receding
            # horizon that a jittery cycle time would otherwise renew every cycle.
            if (tpl[j], tvl[j], tal[j]) != jt.target:
                jt.target = (tpl[j], tvl[j], tal[j])
                inp.target_position = [tpl[j]]
                if inp.minimum_duration != min_duration:
                    inp.minimum_duration = min_duration
            result = None
            # Ruckig's step 1 can fail for a state exactly on its acceleration limit (which its
            # own time-optimal profiles produce); 1e-9 (relative) off that edge it succeeds.
            for nudge in (1.0, _NUDGE):
                inp.current_acceleration, inp.target_velocity = [al[j] * nudge], [tvl[j] * nudge]
                inp.target_acceleration = [tal[j] * nudge]
                try:
                    result = jt.otg.update(inp, out)
                except RuckigError:
                    result = None
                if result in _OK:
                    if nudge != 1.0:
                        self.counters["ruckig_retried"] += 1
                    break
            if result in _OK:
                new_p[j], new_v[j], new_a[j] = out.new_position[0], out.new_velocity[0], out.new_acceleration[0]
            else:
                self.counters[f"ruckig_{getattr(result, 'name', 'exception')}"] += 1
                ok[j] = False
        cand = np.array(new_p), np.array(new_v), np.array(new_a)
        # Ruckig's profiles re-planned every cycle can end a step a few 1e-4 over the velocity
        # limit (seen: a gripper at 90.05 of 90 units/s while its acceleration was still running
        # out); its mean velocity over the step then is too. Such a step is refused like any other.
        ok &= (np.abs(cand[1]) <= V * (1 + 1e-9)) & (np.abs(cand[0] - self.p) <= V * self.period * (1 + 1e-9))
        ok &= self._stops_inside(*cand, limits)
        self._fine &= ok
        if not ok.all():
            stop = self._stop_step(limits)
            self.counters["stop_steps"] += 1
            bad = ~ok
            for c, s in zip(cand, stop, strict=True):
                c[bad] = s[bad]
        self._accept(*cand)
        return self.p

    def brake(self, limits: KinematicLimits) -> np.ndarray:
        """One period of the fastest jerk-limited stop (a hold once at rest)."""
        self._fine[:] = False
        self._accept(*self._stop_step(limits))
        return self.p

    @property
    def at_rest(self) -> bool:
        return bool(np.all(np.abs(self.v) < 1e-9) and np.all(np.abs(self.a) < 1e-9))

    # ---- internals
    def _fine_step(self, reference: tuple[State, State], limits: KinematicLimits) -> tuple[np.ndarray, State]:
        """One constant-jerk step along the reference, per joint; mask of the joints that may take it.

        Jerk = the reference's mean jerk over the step + triple-pole state feedback (poles at
        -FINE_POLE rad/s) on the error at the current command's time, clipped to +-J and to what
        keeps |a| <= A and |v| <= V over the step. A joint takes it only if its reference is
        inside the limits (with headroom) and its error is small enough that the feedback stays
        well inside the jerk limit (entry: <= FINE_ENTRY x J; staying: <= 1 x J), so the
        linear law never runs saturated for long (a saturated triple integrator can diverge).
        """
        (rp0, rv0, ra0), (rp1, rv1, ra1) = reference
        V, A, J = limits.max_velocity, limits.max_acceleration, limits.max_jerk
        dt = self.period
        w = FINE_POLE
        ep, ev, ea = rp0 - self.p, rv0 - self.v, ra0 - self.a
        fb = w**3 * ep + 3 * w * w * ev + 3 * w * ea
        size = w**3 * np.abs(ep) + 3 * w * w * np.abs(ev) + 3 * w * np.abs(ea)
        j_ff = (ra1 - ra0) / dt
        feasible = (np.abs(rv1) <= 0.95 * V) & (np.abs(ra1) <= 0.9 * A) & (np.abs(j_ff) <= 0.8 * J)
        # A reference at rest is a fixed target: Ruckig lands on it exactly (the feedback would
        # only converge exponentially).
        feasible &= (np.abs(rv0) + np.abs(rv1) + np.abs(ra0) + np.abs(ra1)) > 1e-9
        ok = feasible & (size <= np.where(self._fine, 1.0, FINE_ENTRY) * J)
        # (np.minimum/np.maximum: np.clip's Python wrapper costs more than the arithmetic here)
        j = np.minimum(np.maximum(j_ff + fb, -J), J)
        # |a| <= A at the end of the step (a is linear in a step, so all through it).
        j = np.minimum(np.maximum(j, (-A - self.a) / dt), (A - self.a) / dt)
        a1 = self.a + j * dt
        v1 = self.v + self.a * dt + 0.5 * j * dt * dt
        p1 = self.p + self.v * dt + 0.5 * self.a * dt * dt + j * dt**3 / 6
        # |v| <= V at the end of the step and at the step's velocity extremum (where a = 0), and
        # from v1 the acceleration can still be taken to zero without passing V.
        with np.errstate(divide="ignore", invalid="ignore"):
            tz = np.where(j != 0, -self.a / j, -1.0)
        inside = (tz > 0) & (tz < dt)
        v_ext = np.where(inside, self.v + self.a * tz + 0.5 * j * tz * tz, v1)
        v_brake = v1 + a1 * np.abs(a1) / (2 * J)
        ok &= (np.abs(v1) <= V) & (np.abs(v_ext) <= V) & (np.abs(v_brake) <= V)
        self._fine = ok
        return ok, (p1, v1, a1)

    def _set_joint_limits(self, limits: KinematicLimits) -> None:
        if self._joint_limits is limits:
            return
        for j, jt in enumerate(self._joints):
            jt.inp.max_velocity = [float(limits.max_velocity[j])]
            jt.inp.max_acceleration = [float(limits.max_acceleration[j])]
            jt.inp.max_jerk = [float(limits.max_jerk[j])]
        self._joint_limits = limits

    def _forward_reachable(
        self, target_p: np.ndarray, target_v: np.ndarray, limits: KinematicLimits
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lower |target velocity| to what accelerating over the distance to the target can reach.

        A target ahead at a speed the joint cannot build up before getting there has only
        time-optimal solutions that first move backwards to gain run-up (seen with a lagging
        command starting on a moving chunk); asking for the reachable speed instead keeps the
        motion monotonic, and the next cycles catch up. The current acceleration counts: a joint
        already speeding up towards the target reaches a zero-acceleration state at
        u + a^2/(2J) (one slowing down at u - a^2/(2J)); ignoring it capped joints that were
        on their way (lag) and let braking ones ask for too much. Returns the velocities and
        the mask of joints that were capped.
        """
        d = target_p - self.p
        dist = np.abs(d)
        speed = np.abs(target_v)
        sd = np.sign(d)
        A, J = limits.max_acceleration, limits.max_jerk
        a_fwd = sd * self.a
        u = np.maximum(sd * self.v + a_fwd * np.abs(a_fwd) / (2 * J), 0.0)  # speed towards the target at a = 0
        # Cheap forward check first: most cycles every joint can reach its target speed in time.
        dv = np.maximum(speed - u, 0.0)
        need = np.where(
            dv < A * A / J, (u + speed) * np.sqrt(dv / J), (speed**2 - u**2) / (2 * A) + (u + speed) * A / (2 * J)
        )
        cap = (sd * target_v > 0) & (need > dist)
        if not cap.any():
            return target_v, cap
        out = np.array(target_v, dtype=float)
        reach = reachable_speed(dist[cap], u[cap], A[cap], J[cap])
        out[cap] = np.sign(target_v[cap]) * np.minimum(speed[cap], reach)
        return out, cap

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        # A DoF that starts outside the limits (measured start pose) may not go further out.
        return np.minimum(self.lower, self.p), np.maximum(self.upper, self.p)

    def _stops_inside(self, p: np.ndarray, v: np.ndarray, a: np.ndarray, limits: KinematicLimits) -> np.ndarray:
        """Per DoF: does the fastest stop from (p, v, a) stay within the position limits?"""
        lo, hi = self._bounds()
        A, J = limits.max_acceleration, limits.max_jerk
        # Bound first (numpy, all joints): the stop never runs faster than V = |v| + a^2/(2J)
        # and lasts at most |a|/J + V/A + A/J. Only joints that bound reaches a limit with get
        # the exact closed form.
        speed = np.abs(v) + a * a / (2 * J)
        reach = speed * (np.abs(a) / J + speed / A + A / J)
        ok: np.ndarray = (p - reach >= lo - _TOL) & (p + reach <= hi + _TOL)
        close = ~ok
        if close.any():
            mn, mx = stop_span(p[close], v[close], a[close], A[close], J[close])
            ok[close] = (mn >= lo[close] - _TOL) & (mx <= hi[close] + _TOL)
        return ok

    def _stop_step(self, limits: KinematicLimits) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        inp = self._stop_in
        if self._stop_limits is not limits:
            inp.max_velocity = limits.max_velocity.tolist()
            inp.max_acceleration = limits.max_acceleration.tolist()
            inp.max_jerk = limits.max_jerk.tolist()
            self._stop_limits = limits
        n = self.p.size
        if np.all(np.abs(self.v) < 1e-12) and np.all(np.abs(self.a) < 1e-12):
            return self.p.copy(), np.zeros(n), np.zeros(n)  # at rest: hold exactly, no round-off creep
        inp.current_position, inp.current_velocity = self.p.tolist(), self.v.tolist()
        result = None
        for nudge in (1.0, _NUDGE):  # same numerical edge as in track()
            inp.current_acceleration = (self.a * nudge).tolist()
            try:
                result = self._stop.update(inp, self._stop_out)
            except RuckigError:
                result = None
            if result in _OK:
                out = self._stop_out
                return np.array(out.new_position), np.array(out.new_velocity), np.array(out.new_acceleration)
        # Ruckig refused (seen: its velocity interface failing in step 1 for a gripper state):
        # step the same time-optimal stop in closed form (stopping.py, checked against Ruckig).
        self.counters[f"stop_{getattr(result, 'name', 'exception')}_closed_form"] += 1
        rows = zip(
            self.v.tolist(), self.a.tolist(), limits.max_acceleration.tolist(), limits.max_jerk.tolist(), strict=True
        )
        step = np.array([stop_step(v, a, A, J, self.period) for v, a, A, J in rows])
        return self.p + step[:, 0], step[:, 1], step[:, 2]

    def _accept(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        lo, hi = self._bounds()
        clipped = np.minimum(np.maximum(p, lo), hi)
        if np.any(np.abs(clipped - p) > 1e-7):
            self.counters["hard_clips"] += 1  # never expected; counted so a test can tell
        self.p, self.v, self.a = clipped, np.asarray(v, dtype=float), np.asarray(a, dtype=float)
