"""Subtask progress from robot signals, without ROS (the subtask_monitor_node feeds it).

Time is injected: call update(now, grippers=..., ee_speed=... | joint_velocities=..., hand_positions=...)
at any rate.
Advance rules per subtask verb:
    Pick up   : a gripper closes during the subtask, then stops (stays within grasp_still_band) for
                grasp_hold_s at a value between empty_closed_below and gripper_closed_below: the
                fingers are blocked by an object (GraspDetector). One that closes fully (empty)
                does not count unless pick_requires_object is False; one still closing does not.
                Then the lift: the holding hand rises pick_lift_m (with hand_positions), or, without
                them, pick_lift_s passes.
    Place     : the gripper that picked opens and stays open for release_hold_s, after the arm
                moved during the subtask (the transport); without motion signals only the opening.
    Open, Close : a gripper was closed during the subtask (on the handle) and has been open again
                for release_hold_s: grasp, pull or push, let go (open_close_by_grasp; the drawer
                tasks' experts). Without gripper readings, or with open_close_by_grasp False, the
                rule of Move arm to.
    Move arm to, Push : the arm moved, then settled (speed below the settle level) for settle_s.
    any       : after the subtask's timeout: advance (on_timeout="advance") or only flag it.
Manual advance and reset are there for the operator (services of the node).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np

from atomvla_core.robot.spec import SIDES, arm_slice
from atomvla_core.subtasks.plan import SubtaskPlan
from atomvla_core.subtasks.vocabulary import CLOSE, OPEN, PICK, PLACE, VERBS


@dataclass(frozen=True)
class ProgressConfig:
    # Grasp thresholds, measured in the sim (benchmarks/grasp_detection.py: 10 expert + 10 aimed-off
    # episodes, 100 Hz feedback). The gripper closes at ~100 units/s. On the 4 cm cube it stops at
    # 39.3-40.7 (drift <= 0.6 units in the first 0.4 s, <= 0.9 over the hold); one off-centre grasp on
    # the cube's edge stopped at 55-58. Closed on air or beside the cube it reads 0.00-0.07. Fingers
    # opened inside the bowl after the release stop at 71-79 against its wall (no grasp: not closing).
    # The old rule (below 85 for 0.5 s) fired on an empty close still passing ~35-45 on its way to 0.
    gripper_closed_below: float = 85.0  # measured 0..100: closing/closed below (an object may stop it early)
    gripper_open_above: float = 92.0  # open again above (hysteresis against noise)
    empty_closed_below: float = 5.0  # fully closed on nothing below this (pads meet at 0)
    grasp_still_band: float = 2.0  # units: "stopped" = stays within this of where it stopped (~1 mm per finger)
    grasp_hold_s: float = 0.5  # stopped this long on an object = in hand
    release_hold_s: float = 0.3
    pick_requires_object: bool = True  # an empty close is a missed grasp: stay on "Pick up"
    # "Pick up" is done once the object has been in hand this much longer than grasp_hold_s: the
    # lift. The demos' labels end "Pick up" at the top of the expert's 15 cm lift, 2.0-2.15 s after
    # this detector fires (seeds 0-5); switching at the grasp itself handed the policy "Place ..."
    # with the cube still on the table, a state it had only seen just before the release, and it
    # opened the gripper. 0: done at the grasp.
    pick_lift_s: float = 2.0
    # With the hands' positions (update(hand_positions=...), the grasp frames in base_link), "Pick
    # up" is done once the hand holding the object has risen this far above where it was when the
    # grasp was detected, however long that takes (the expert lifts 15 cm), and pick_lift_s is not
    # used: a policy that grasped but had not lifted yet was handed "Place ..." by the timer alone,
    # with the cube on the table, and opened the gripper where it stood (held-out seeds 1005, 1017).
    pick_lift_m: float | None = 0.10  # None: the clock (pick_lift_s) even with hand positions
    # Drops during "Place ..." send the monitor back to "Pick up ..." (the plan's pick before it),
    # so the policy picks the object again instead of hovering over it until the episode ends:
    #  - the holding gripper closes on nothing (below empty_closed_below): the object slipped out;
    #  - it opens with the hand (hand_positions) less than place_min_travel_m in the table plane
    #    from where "Pick up" ended: let go where it was lifted, not placed (the sim's layouts put
    #    the bowl >= 15 cm from the cube; seen on held-out seeds after an early "Place").
    retry_on_drop: bool = True
    place_min_travel_m: float = 0.05
    ee_move_speed: float = 0.05  # m/s: the end effector is moving above this ...
    ee_settle_speed: float = 0.02  # ... and settled below this
    joint_move_speed: float = 0.2  # rad/s (2-norm over one arm's 6 joints), used without ee_speed
    joint_settle_speed: float = 0.05
    settle_s: float = 0.5
    # "Open/Close the drawer" ends when the hand lets go of the handle: the arm stands still for ~1.3 s
    # while the gripper closes on it, so motion-then-settling ended the subtask before the pull
    open_close_by_grasp: bool = True
    subtask_timeout_s: float | None = 30.0  # None: no timeout
    on_timeout: Literal["advance", "flag"] = "advance"

    def __post_init__(self) -> None:
        if not self.gripper_closed_below < self.gripper_open_above:
            raise ValueError("gripper_closed_below must be below gripper_open_above (hysteresis)")
        if not 0.0 <= self.empty_closed_below < self.gripper_closed_below:
            raise ValueError(
                "empty_closed_below must be in 0..gripper_closed_below (an object stops the gripper between them)"
            )
        if self.pick_lift_s < 0:
            raise ValueError(f"pick_lift_s={self.pick_lift_s}: use >= 0 s")
        if self.pick_lift_m is not None and not self.pick_lift_m >= 0:
            raise ValueError(f"pick_lift_m={self.pick_lift_m}: use >= 0 m")
        if not self.place_min_travel_m >= 0:
            raise ValueError(f"place_min_travel_m={self.place_min_travel_m}: use >= 0 m")
        if not self.grasp_still_band > 0:
            raise ValueError(f"grasp_still_band={self.grasp_still_band}: use > 0 gripper units")
        if self.on_timeout not in ("advance", "flag"):
            raise ValueError(f"on_timeout {self.on_timeout!r}: use 'advance' or 'flag'")


@dataclass(frozen=True)
class ProgressStatus:
    index: int  # current subtask (len(plan) - 1 once done)
    count: int
    instruction: str  # the subtask to publish
    elapsed_s: float  # time in the current subtask
    done: bool
    timed_out: bool  # the current subtask ran past its timeout (with on_timeout="flag")
    last_advance_reason: str
    advances: int  # entries of the history: advances and steps back
    retries: int = 0  # steps back to "Pick up" after a drop (retry_on_drop)

    def to_diagnostics(self) -> dict[str, str]:
        """Key/values for a diagnostic_msgs/DiagnosticStatus."""
        return {
            "subtask_index": str(self.index),
            "subtask_count": str(self.count),
            "subtask": self.instruction,
            "elapsed_s": f"{self.elapsed_s:.2f}",
            "done": str(self.done).lower(),
            "timed_out": str(self.timed_out).lower(),
            "last_advance_reason": self.last_advance_reason,
            "advances": str(self.advances),
            "retries": str(self.retries),
        }


class GraspDetector:
    """One gripper's grasp state from its measured position alone (0..100), at any update rate.

    closed   hysteresis: below gripper_closed_below, open again above gripper_open_above.
    stopped  the position stayed within grasp_still_band of the value it stopped at; measured
             against that anchor, not sample to sample, so a slow creep at any rate breaks it too.
    grasp(now) -> ("object" | "empty" | "", held_s): closed, stopped for >= grasp_hold_s after a
             closing motion, at or above empty_closed_below ("object": the fingers are blocked) or
             below it ("empty"). A gripper stopped while OPENING is no grasp: in the sim, fingers
             opened inside the bowl after a release stop at 71-79 against its wall.
    """

    def __init__(self, config: ProgressConfig) -> None:
        self.config = config
        self.closed = False
        self.restart()

    def restart(self) -> None:
        """Forget the timers (a clock jump); the hysteresis state is physical and kept."""
        self.closed_since: float | None = None
        self._anchor: float | None = None
        self._still_since: float | None = None
        self._closing = False  # the last move beyond the band was towards closed
        self.value = float("nan")

    def update(self, now: float, g: float) -> None:
        cfg = self.config
        if g is None or not np.isfinite(g):
            return
        was = self.closed
        self.closed = g < cfg.gripper_closed_below if not was else g <= cfg.gripper_open_above
        if self.closed and not was:
            self.closed_since = now
        elif not self.closed:
            self.closed_since = None
        if self._anchor is None or abs(g - self._anchor) > cfg.grasp_still_band:
            # with no history, assume it came from open (as the hysteresis does)
            self._closing = g < (self._anchor if self._anchor is not None else cfg.gripper_open_above)
            self._anchor, self._still_since = g, now
        self.value = float(g)

    def grasp(self, now: float) -> tuple[str, float]:
        cfg = self.config
        if not self.closed or not self._closing or self.closed_since is None or self._still_since is None:
            return "", 0.0
        held = now - max(self.closed_since, self._still_since)
        if held < cfg.grasp_hold_s - 1e-9:
            return "", held
        if self.value < cfg.empty_closed_below:
            return "empty", held
        return ("object", held) if self.value < cfg.gripper_closed_below else ("", held)


@dataclass
class _Signals:
    """Per-subtask memory, cleared on every advance."""

    closed: dict[str, bool] = field(default_factory=dict)  # hysteresis state per side
    closed_since: dict[str, float | None] = field(default_factory=dict)  # closed during this subtask since
    open_since: dict[str, float | None] = field(default_factory=dict)  # re-opened (after closed) since
    was_closed: dict[str, bool] = field(default_factory=dict)  # closed at some point in this subtask
    in_hand_since: dict[str, float | None] = field(default_factory=dict)  # grasp detected, still closed on it
    grasp_height: dict[str, float | None] = field(default_factory=dict)  # hand z when the grasp was detected
    moved: bool = False
    still_since: float | None = None


def _verb(instruction: str) -> str:
    for v in VERBS:
        if instruction.startswith(v + " "):
            return v
    return ""


def hand_positions(kinematics, q14: np.ndarray) -> np.ndarray:
    """(2, 3): the (left, right) grasp frames' positions in base_link for the 14-D joints; a row of
    NaN for an arm whose joints are not all finite (no feedback yet)."""
    from atomvla_core.robot.kinematics import GRASP_FRAMES

    q = np.asarray(q14, dtype=float)
    finite = np.where(np.isfinite(q), q, 0.0)  # grippers do not move the grasp frames
    frames = [GRASP_FRAMES[s] for s in SIDES]
    poses = kinematics.fk(finite, frames=frames)  # one forward pass for both hands (asked every cycle)
    out = np.array([poses[f][:3, 3] for f in frames])
    for i, s in enumerate(SIDES):
        if not np.all(np.isfinite(q[arm_slice(s)])):
            out[i] = np.nan
    return out


class SubtaskProgressTracker:
    def __init__(self, plan: SubtaskPlan, now: float, config: ProgressConfig = ProgressConfig()) -> None:
        self.config = config
        self._hands: dict[str, np.ndarray | None] = {s: None for s in SIDES}  # latest hand_positions (physical)
        self._pick_xy: dict[str, np.ndarray | None] = {s: None for s in SIDES}  # hand where "Pick up" ended
        self.set_plan(plan, now)

    # --- plan control -------------------------------------------------------------------------
    def set_plan(self, plan: SubtaskPlan, now: float) -> None:
        self.plan = plan
        self.history: list[tuple[float, int, str]] = []  # (time, index advanced from, reason)
        self._active_side: str | None = None
        self.retries = 0  # steps back to "Pick up" after a drop
        self._held_object = False  # the last "Pick up" ended on an object in hand (the drop rules apply)
        self._grasp = {s: GraspDetector(self.config) for s in SIDES}  # survives advances: the gripper is physical
        self._start(0, now, "plan set")
        self._done = False

    def reset(self, now: float) -> None:
        self.set_plan(self.plan, now)
        self._last_reason = "reset"

    def advance(self, now: float, reason: str = "manual advance") -> ProgressStatus:
        self._advance(now, reason)
        return self.status(now)

    # --- signals --------------------------------------------------------------------------------
    def update(
        self,
        now: float,
        grippers: Sequence[float] | None = None,
        ee_speed: float | Sequence[float] | None = None,
        joint_velocities: np.ndarray | Sequence[float] | None = None,
        hand_positions: np.ndarray | Sequence[Sequence[float]] | None = None,
    ) -> ProgressStatus:
        """Feed the latest signals: grippers (left, right) measured 0..100; ee_speed m/s (one value
        or per side) or joint_velocities rad/s (14-D policy order or 12-D arms only); hand_positions
        (2, 3) the (left, right) grasp frames in base_link, m (hand_positions(); the lift and travel
        rules), a row with NaN where that arm's position is unknown."""
        if hand_positions is not None:
            h = np.asarray(hand_positions, dtype=float)
            if h.shape != (2, 3):
                raise ValueError(f"hand_positions must be (left, right) x (x, y, z), got shape {h.shape}")
            self._hands = {s: (p.copy() if np.all(np.isfinite(p)) else None) for s, p in zip(SIDES, h, strict=True)}
        if now < self._last_now:  # clock went back (sim reset): restart the timers, keep the index
            self._start(self.index, now, self._last_reason)
            for det in self._grasp.values():
                det.restart()
        self._last_now = now
        if self._done:
            return self.status(now)
        cfg = self.config
        sig = self._sig
        if grippers is not None:
            for side, g in zip(SIDES, grippers, strict=True):
                if g is None or not np.isfinite(g):
                    continue
                det = self._grasp[side]
                was = det.closed
                det.update(now, g)
                closed = det.closed
                if closed:  # (a subtask may start with the gripper already closed, e.g. on a handle)
                    sig.was_closed[side] = True
                if closed and not was:
                    sig.closed_since[side] = now
                    sig.was_closed[side] = True
                    sig.open_since[side] = None
                elif not closed and was:
                    sig.closed_since[side] = None
                    sig.in_hand_since[side] = None
                    sig.open_since[side] = now if sig.was_closed.get(side) or self._transport_side(side) else None
        speed, move, settle = self._speed(ee_speed, joint_velocities)
        if speed is not None:
            if speed > move:
                sig.moved, sig.still_since = True, None
            elif speed < settle:
                sig.still_since = now if sig.still_since is None else sig.still_since
            else:
                sig.still_since = None
        self._have_motion = self._have_motion or speed is not None
        reason = self._rule(now, grippers)
        if reason:
            self._advance(now, reason)
        else:
            timeout = self.plan.timeout_for(self.index, cfg.subtask_timeout_s)
            if timeout is not None and now - self._t0 >= timeout:
                if cfg.on_timeout == "advance":
                    self._advance(now, f"timeout after {timeout:g} s")
                else:
                    self._timed_out = True
        return self.status(now)

    def status(self, now: float) -> ProgressStatus:
        return ProgressStatus(
            index=self.index,
            count=len(self.plan),
            instruction=self.plan.steps[self.index],
            elapsed_s=max(0.0, now - self._t0),
            done=self._done,
            timed_out=self._timed_out,
            last_advance_reason=self._last_reason,
            advances=len(self.history),
            retries=self.retries,
        )

    @property
    def current(self) -> str:
        return self.plan.steps[self.index]

    # --- internals ------------------------------------------------------------------------------
    def _start(self, index: int, now: float, reason: str) -> None:
        self.index = index
        self._t0 = now
        self._last_now = now
        self._last_reason = reason
        self._timed_out = False
        self._have_motion = False
        self._sig = _Signals()

    def _advance(self, now: float, reason: str) -> None:
        if self._done:
            return
        self.history.append((now, self.index, reason))
        if self.index + 1 >= len(self.plan):
            self._done = True
            self._last_reason = reason
            self._timed_out = False
            return
        self._start(self.index + 1, now, reason)

    def _travel(self, side: str) -> float | None:
        """Table-plane distance of the hand from where "Pick up" ended (None: unknown)."""
        start, hand = self._pick_xy[side], self._hands[side]
        return None if start is None or hand is None else float(np.linalg.norm(hand[:2] - start))

    def _back_to_pick(self, now: float, reason: str) -> str | None:
        """Step back to the plan's last "Pick up" before the current subtask; returns None (no
        advance) after doing so, or the reason unchanged when there is none to go back to."""
        picks = [i for i in range(self.index) if _verb(self.plan.steps[i]) == PICK]
        if not picks:
            return reason  # nothing to retry: the old behaviour, advance
        self.history.append((now, self.index, reason + ": back to " + repr(self.plan.steps[picks[-1]])))
        self._start(picks[-1], now, reason)
        self.retries += 1
        return None

    def _height(self, side: str) -> float | None:
        p = self._hands[side]
        return None if p is None else float(p[2])

    def _transport_side(self, side: str) -> bool:
        # Place starts with the object already in hand: the opening of the picking gripper counts.
        return _verb(self.current) == PLACE and side == (self._active_side or side)

    def _speed(self, ee_speed, joint_velocities) -> tuple[float | None, float, float]:
        cfg = self.config
        side = self._active_side
        if ee_speed is not None:
            v = np.atleast_1d(np.asarray(ee_speed, dtype=float))
            if len(v) == 2 and side is not None:
                v = v[SIDES.index(side)]
            return (float(np.max(v)) if np.all(np.isfinite(v)) else None), cfg.ee_move_speed, cfg.ee_settle_speed
        if joint_velocities is not None:
            q = np.asarray(joint_velocities, dtype=float)
            if q.shape == (14,):
                per = {s: float(np.linalg.norm(q[arm_slice(s)])) for s in SIDES}
            elif q.shape == (12,):
                per = {"left": float(np.linalg.norm(q[:6])), "right": float(np.linalg.norm(q[6:]))}
            else:
                raise ValueError(f"joint_velocities must have 14 (policy order) or 12 (arms) values, got {q.shape}")
            vals = [per[side]] if side is not None else list(per.values())
            if not np.all(np.isfinite(vals)):
                return None, cfg.joint_move_speed, cfg.joint_settle_speed
            return max(vals), cfg.joint_move_speed, cfg.joint_settle_speed
        return None, 0.0, 0.0

    def _rule(self, now: float, grippers: Sequence[float] | None) -> str | None:
        cfg, sig, verb = self.config, self._sig, _verb(self.current)
        if verb == PICK:
            for side in SIDES:
                if sig.closed_since.get(side) is None:  # must close during this subtask
                    continue
                det = self._grasp[side]
                kind, held = det.grasp(now)
                since = sig.in_hand_since.get(side)
                if kind == "object" and since is None:
                    since = sig.in_hand_since[side] = now - (held - cfg.grasp_hold_s)
                    sig.grasp_height[side] = self._height(side)
                elif since is not None and not (det.closed and det.value >= cfg.empty_closed_below):
                    since = sig.in_hand_since[side] = None  # opened or closed on nothing: dropped
                    sig.grasp_height[side] = None
                # once detected, the object stays in hand while the gripper stays closed on it: a
                # slow drift of the reading (an object slipping or squeezed) is no reason to wait
                if since is not None:
                    h, lift_m = self._height(side), cfg.pick_lift_m
                    if h is not None and lift_m is not None:  # the lift rule: the hand must have risen
                        start = sig.grasp_height.get(side)
                        if start is None:  # positions began after the detection
                            start = sig.grasp_height[side] = h
                        risen = h - start
                        if risen < lift_m - 1e-9:
                            continue  # in hand, not lifted (yet)
                        lifted = f"lifted {100 * risen:.0f} cm"
                    elif now - since < cfg.pick_lift_s - 1e-9:
                        continue  # in hand, still lifting (by the clock)
                    else:
                        lifted = "lifted"
                    self._active_side = side
                    hand = self._hands[side]
                    self._pick_xy[side] = None if hand is None else hand[:2].copy()
                    self._held_object = True
                    return (
                        f"{side} gripper closed and held {now - since + cfg.grasp_hold_s:.2f} s at "
                        f"{det.value:.0f} (object in hand, {lifted})"
                    )
                if kind == "empty" and not cfg.pick_requires_object:
                    self._active_side = side
                    self._held_object = False  # nothing to drop
                    return f"{side} gripper fully closed for {held:.2f} s (no object detected)"
            return None
        if verb == PLACE:
            sides = [self._active_side] if self._active_side else list(SIDES)
            for side in sides:
                det = self._grasp[side]
                retry = cfg.retry_on_drop and self._held_object
                if retry and self._active_side == side and det.grasp(now)[0] == "empty":
                    return self._back_to_pick(now, f"{side} gripper closed on nothing during the place (object lost)")
                since = sig.open_since.get(side)
                if since is None or now - since < cfg.release_hold_s:
                    continue
                if self._have_motion and not sig.moved:
                    continue  # opened without a transport: not a place
                travel = self._travel(side)
                if retry and travel is not None and travel < cfg.place_min_travel_m:
                    return self._back_to_pick(
                        now, f"{side} gripper opened {100 * travel:.0f} cm from where it lifted the object (dropped)"
                    )
                moved = "" if travel is None else f", {100 * travel:.0f} cm from the pick"
                return f"{side} gripper opened after transport (open {now - since:.2f} s{moved})"
            return None
        if verb in (OPEN, CLOSE) and cfg.open_close_by_grasp and grippers is not None:
            for side in SIDES:
                since = sig.open_since.get(side)
                if sig.was_closed.get(side) and since is not None and now - since >= cfg.release_hold_s:
                    self._active_side = side
                    return f"{side} gripper closed on the handle and let go (open {now - since:.2f} s)"
            return None
        if verb:  # Move arm to / Push (and Open / Close without gripper readings): motion then settling
            if sig.moved and sig.still_since is not None and now - sig.still_since >= cfg.settle_s:
                return f"arm settled for {now - sig.still_since:.2f} s after moving"
        return None
