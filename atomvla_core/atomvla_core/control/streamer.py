"""ChunkStreamer: time-indexed action chunks in, one limit-safe 14-D command per control cycle out.

Each accepted chunk becomes a smooth reference (reference.SmoothReference): for the arm a
least-squares cubic (spline) through its steps, C2, with velocity and acceleration; for the
grippers its straight segments. Past the chunk's last step the arm's motion carries on, its end
velocity fading to rest over `coast` s (a chunk end is not a stop: the next chunk is often late,
and braking towards the last step and surging when it arrives tracked 13x worse than linear
interpolation). A new chunk takes over through a blend (reference.ChunkBlend): the difference
between the old and the new reference at the switch fades out over `blend` s (C2), so chunks
that disagree are averaged across the switch instead of stepped between; steps already in the
past are never visited.

Per cycle the follower (RuckigFollower) moves the commanded state (p, v, a) one cycle along the
reference: a joint near it follows it with a jerk-limited feed-forward + feedback step (the
"fine" tracker: no lag on a curve), any other joint is steered by its Ruckig towards the
reference's state (position, velocity, acceleration) `lookahead` ahead, due at that time, which
catches up time-optimally from far away. Either way the step is a jerk-limited continuation of
the commanded state and keeps the stop-inside-the-limits invariant. Time is always passed in
(`now`, seconds, the clock of the chunk stamps); the command advances by the time since the
previous step (0.5..2 control periods).

States
  holding              at start (the measured pose) and after a reset: stays put until a chunk
  following            a valid chunk is the reference (also just after its end, coasting to rest)
  stopped_by_watchdog  no chunk covered the present for chunk_timeout: jerk-limited stop, hold
  estopped             e-stop: fastest stop the full limits allow, hold, latched until reset()
  tracking_fault       feedback left the command for too long: controlled stop, latched until reset()
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from atomvla_core.robot import ARM_INDICES, GRIPPER_INDICES, JOINT_NAMES, JointLimits

from .chunk import ActionChunk, ChunkReference
from .envelope import SafetyConfig, SafetyEnvelope
from .errors import ChunkRejected, RejectReason
from .follower import RuckigFollower
from .guard import TrackingGuard
from .reference import ChunkBlend, SmoothReference, State
from .watchdog import ChunkWatchdog


class StreamerState(StrEnum):
    HOLDING = "holding"
    FOLLOWING = "following"
    STOPPED_BY_WATCHDOG = "stopped_by_watchdog"
    ESTOPPED = "estopped"
    TRACKING_FAULT = "tracking_fault"


LATCHED_STATES = (StreamerState.ESTOPPED, StreamerState.TRACKING_FAULT)


@dataclass(frozen=True)
class StreamerConfig:
    control_period: float = 0.01  # s (100 Hz): the nominal time between step() calls
    lookahead: float = 0.15  # s: Ruckig aims at the reference's state this far ahead, due at that time
    chunk_timeout: float = 0.2  # s past the last step of the newest chunk before the watchdog stops
    coast: float = 0.2  # s: past a chunk's end its end velocity fades to 0 over this (0: stop on the last step)
    blend: float = 0.2  # s: a new chunk takes over from the previous reference over this (0: at once)
    gripper_binarize_threshold: float | None = None  # e.g. 50: grippers snap to open/closed
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        if self.control_period <= 0 or self.lookahead < 0 or self.chunk_timeout <= 0:
            raise ValueError("control_period and chunk_timeout must be > 0, lookahead >= 0")
        if self.coast < 0 or self.blend < 0:
            raise ValueError(f"coast and blend must be >= 0, got {self.coast}, {self.blend}")
        t = self.gripper_binarize_threshold
        if t is not None and not 0.0 < t < 100.0:
            raise ValueError(f"gripper_binarize_threshold must be in (0, 100) or None, got {t}")


@dataclass(frozen=True)
class StreamerStatus:
    state: StreamerState
    accepted: int
    rejections: dict[str, int]
    watchdog_stops: int
    estops: int
    tracking_faults: int
    margin_clipped_chunks: int
    tracking_error: float  # rad, arm, last feedback
    worst_tracking_error: float
    planner: dict[str, int]  # stop_steps (a DoF braked to stay inside the limits), ruckig_<error>, hard_clips

    def as_dict(self) -> dict[str, object]:
        d: dict[str, object] = {
            "state": self.state.value,
            "accepted": self.accepted,
            "rejected_total": sum(self.rejections.values()),
            "watchdog_stops": self.watchdog_stops,
            "estops": self.estops,
            "tracking_faults": self.tracking_faults,
            "margin_clipped_chunks": self.margin_clipped_chunks,
            "tracking_error_rad": round(self.tracking_error, 6),
            "worst_tracking_error_rad": round(self.worst_tracking_error, 6),
        }
        d.update({f"rejected.{r.value}": self.rejections.get(r.value, 0) for r in RejectReason})
        d.update({f"planner.{k}": v for k, v in sorted(self.planner.items())})
        return d


class ChunkStreamer:
    def __init__(
        self,
        initial_position: np.ndarray,
        now: float,
        config: StreamerConfig = StreamerConfig(),
        limits: JointLimits | None = None,
    ) -> None:
        """Start holding `initial_position` (the measured pose, 14-D): nothing moves before a chunk."""
        p0 = np.asarray(initial_position, dtype=float)
        if p0.shape != (len(JOINT_NAMES),) or not np.all(np.isfinite(p0)):
            raise ValueError(f"initial_position must be {len(JOINT_NAMES)} finite values, got {p0}")
        self.config = config
        self.envelope = SafetyEnvelope(config.safety, limits)
        self._follower = RuckigFollower(p0, config.control_period, self.envelope.lower, self.envelope.upper)
        self._watchdog = ChunkWatchdog(config.chunk_timeout)
        arm = np.zeros(len(JOINT_NAMES), dtype=bool)
        arm[list(ARM_INDICES)] = True
        self._guard = TrackingGuard(config.safety.tracking_error_threshold, config.safety.tracking_error_cycles, arm)
        self._grippers = list(GRIPPER_INDICES)
        self._state = StreamerState.HOLDING
        self._ref: ChunkReference | None = None
        self._smooth: SmoothReference | None = None  # what Ruckig aims at (spline, coast)
        self._blend: ChunkBlend | None = None  # the previous reference fading out
        self._arm = arm
        self._last_stamp: float | None = None
        self._last_now = float(now)
        self._dt = config.control_period
        self._counts: Counter[str] = Counter()
        self.rejections: Counter[str] = Counter()

    # ---- inputs
    def submit(self, chunk: ActionChunk, now: float) -> None:
        """Follow `chunk` from now on, or raise ChunkRejected (counted) and keep the current plan."""
        try:
            if self._state in LATCHED_STATES:
                raise ChunkRejected(RejectReason.LATCHED, f"{self._state.value} is latched; call reset first")
            ref = self.envelope.validate(chunk, now, self._follower.p, self._last_stamp, self.config.chunk_timeout)
        except ChunkRejected as e:
            self.rejections[e.reason.value] += 1
            raise
        if self.envelope.needs_margin_clip(chunk):
            self._counts["margin_clipped_chunks"] += 1
        smooth = SmoothReference(ref, self._arm, self.config.coast)
        self._blend = self._handover(smooth, now)
        self._ref, self._smooth = ref, smooth
        self._last_stamp = chunk.stamp
        self._watchdog.feed(ref.end_time)
        self._counts["accepted"] += 1
        self._state = StreamerState.FOLLOWING

    def estop(self, now: float) -> None:
        """Stop as fast as the full limits allow and hold; latched until reset()."""
        if self._state != StreamerState.ESTOPPED:
            self._counts["estops"] += 1
        self._state = StreamerState.ESTOPPED
        self._drop_chunk()

    def reset(self, now: float) -> tuple[bool, str]:
        """Release an e-stop or tracking fault once the command is at rest; then hold until a chunk."""
        if self._state not in LATCHED_STATES:
            return False, f"nothing to reset: state is {self._state.value}"
        if not self._follower.at_rest:
            return False, f"{self._state.value}: still decelerating, call reset again once stopped"
        was = self._state
        self._state = StreamerState.HOLDING
        self._guard.reset()
        return True, f"{was.value} released: holding the current position until a new chunk arrives"

    # ---- the control cycle
    def step(self, now: float, feedback: np.ndarray | None = None) -> np.ndarray:
        """One control cycle: the 14-D command for time `now` (a copy). Call at the control rate.

        The command advances by the time since the previous step, clamped to 0.5..2 control
        periods: a late cycle catches up by at most one period (the command stays within the
        limits in wall time), a stall longer than that is not made up in one jump.
        """
        period = self.config.control_period
        dt = min(max(float(now) - self._last_now, 0.5 * period), 2.0 * period)
        if abs(dt - period) < 1e-6 * period:
            dt = period  # a synthetic clock's round-off: keep Ruckig's delta_time as it is
        self._last_now = float(now)
        self._dt = dt
        self._follower.set_period(dt)
        if feedback is not None and self._state not in LATCHED_STATES:
            if self._guard.update(feedback, self._follower.p):
                self._state = StreamerState.TRACKING_FAULT
                self._counts["tracking_faults"] += 1
                self._drop_chunk()
        env, f = self.envelope, self._follower
        if self._state == StreamerState.ESTOPPED:
            f.brake(env.stopping)
        elif self._state == StreamerState.TRACKING_FAULT:
            f.brake(env.following)
        else:
            if self._ref is not None and self._watchdog.expired(now):
                self._drop_chunk()
                self._state = StreamerState.STOPPED_BY_WATCHDOG
                self._counts["watchdog_stops"] += 1
            if self._ref is None:
                f.brake(env.following)
            else:
                h = self.config.lookahead
                p, v, a = self._targetable(self._reference_state(now + h))
                p, v_ok = env.reachable_target(p, v, env.following)
                a[v_ok != v] = 0.0  # slowed down for a limit ahead: no acceleration towards it either
                # What the fine tracker follows: the reference at the current command's time
                # (one period ago) and at now; joints whose reference leaves the envelope there
                # are left to Ruckig (an infinite velocity is never feasible).
                r0 = self._targetable(self._reference_state(now - dt))
                r1 = self._targetable(self._reference_state(now))
                p1, v1 = env.reachable_target(r1[0], r1[1], env.following)
                r1[1][(p1 != r1[0]) | (v1 != r1[1])] = np.inf
                # The follower's state is the previous cycle's command (one period ago), hence
                # the extra period in the time Ruckig has.
                f.track(p, v_ok, env.following, h + dt, target_acceleration=a, reference=(r0, r1))
        return f.p.copy()

    def _reference_state(self, t: float) -> State:
        """(p, v, a) Ruckig aims at for time t: the chunk's smooth reference plus the fading blend."""
        ref = self._smooth
        assert ref is not None
        p, v, a = ref.state(t)
        b = self._blend
        if b is not None:
            if b.done(t):
                self._blend = None
            else:
                dp, dv, da = b.offset(t)
                p, v, a = p + dp, v + dv, a + da
        return p, v, a

    def _targetable(self, state: State) -> State:
        """Binarised grippers (when configured) snap to open/closed, at rest."""
        p, v, a = state
        thr = self.config.gripper_binarize_threshold
        if thr is not None:
            g, env = self._grippers, self.envelope
            p[g] = np.where(p[g] >= thr, env.upper[g], env.lower[g])
            v[g] = a[g] = 0.0
        return p, v, a

    def _handover(self, new: SmoothReference, now: float) -> ChunkBlend | None:
        """The blend from the reference in use to `new`, starting now.

        It lasts `blend` seconds, up to twice that where the difference is large: the shortest
        such time in which the fading offset needs at most half the jerk limit (quintic: peak
        jerk <= 60|dp|/T^3 + 36|dv|/T^2 + 9|da|/T), so a disagreement stays on the fine
        tracker. Not longer: a velocity offset fading over a long blend drags the reference
        far off both chunks (seen: 1.6 s after a lagging start); Ruckig catches up instead.
        Only while following: from holding or after a stop the command is at rest and Ruckig
        starts from it (the jump check bounded the distance).
        """
        cfg = self.config
        if self._smooth is None or self._state != StreamerState.FOLLOWING or cfg.blend <= 0:
            return None
        old = self._reference_state(now)
        fresh = new.state(now)
        dp, dv, da = (o - n for o, n in zip(old, fresh, strict=True))
        if not (np.any(np.abs(dp) > 1e-12) or np.any(np.abs(dv) > 1e-12) or np.any(np.abs(da) > 1e-12)):
            return None  # the chunks agree here: nothing to blend
        J = 0.5 * self.envelope.following.max_jerk
        T = cfg.blend
        while T < 2 * cfg.blend and np.any(60 * np.abs(dp) / T**3 + 36 * np.abs(dv) / T**2 + 9 * np.abs(da) / T > J):
            T = min(T * 1.1, 2 * cfg.blend)
        return ChunkBlend(now, T, (dp, dv, da))

    def _drop_chunk(self) -> None:
        self._ref = None
        self._smooth = None
        self._blend = None
        self._watchdog.clear()

    # ---- state
    @property
    def state(self) -> StreamerState:
        return self._state

    @property
    def command(self) -> np.ndarray:
        return self._follower.p.copy()

    @property
    def velocity(self) -> np.ndarray:
        return self._follower.v.copy()

    @property
    def acceleration(self) -> np.ndarray:
        return self._follower.a.copy()

    @property
    def reference(self) -> ChunkReference | None:
        return self._ref

    def status(self) -> StreamerStatus:
        c = self._counts
        return StreamerStatus(
            state=self._state,
            accepted=c["accepted"],
            rejections=dict(self.rejections),
            watchdog_stops=c["watchdog_stops"],
            estops=c["estops"],
            tracking_faults=c["tracking_faults"],
            margin_clipped_chunks=c["margin_clipped_chunks"],
            tracking_error=self._guard.last_error,
            worst_tracking_error=self._guard.worst_error,
            planner=dict(self._follower.counters),
        )
