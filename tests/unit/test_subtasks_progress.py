"""SubtaskProgressTracker driven by a synthetic clock and scripted robot signals."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.subtasks.plan import SubtaskPlan
from atomvla_core.subtasks.progress import ProgressConfig, SubtaskProgressTracker

DT = 0.02  # 50 Hz feed
PICK_PLACE = SubtaskPlan(
    "put the red cube into the bowl", ("Pick up the red cube", "Place the red cube into the bowl"), "template"
)
# "Pick up" done at the grasp itself (no lift wait): the tests that time the grasp detector and
# the Place rules use it; test_pick_waits_for_the_lift covers the default pick_lift_s.
AT_GRASP = ProgressConfig(pick_lift_s=0.0)


def _vel(right: float) -> np.ndarray:
    v = np.zeros(14)
    v[7:13] = right / np.sqrt(6)  # 2-norm over the right arm = `right`
    return v


class Script:
    """Feeds (gripper_right, arm speed) segments at DT and records the status after each update."""

    def __init__(self, tracker: SubtaskProgressTracker, t0: float = 0.0) -> None:
        self.tr, self.t = tracker, t0
        self.log: list = []

    def run(self, seconds: float, g_right: float, speed: float | None, g_left: float = 100.0):
        st = None
        for _ in range(int(round(seconds / DT))):
            self.t += DT
            st = self.tr.update(
                self.t, grippers=(g_left, g_right), joint_velocities=None if speed is None else _vel(speed)
            )
            self.log.append(st)
        return st


def test_pick_then_place_advances_on_grasp_and_release() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=AT_GRASP)
    s = Script(tr)
    s.run(1.0, 100, 0.8)  # approach
    st = s.run(0.3, 45, 0.0)  # closing on the cube, not yet held long enough
    assert st.index == 0 and not st.done
    st = s.run(0.3, 45, 0.0)
    assert st.index == 1 and st.instruction == "Place the red cube into the bowl"
    assert "right gripper closed and held" in st.last_advance_reason and "object in hand" in st.last_advance_reason
    t_grasp = next(x for x in s.log if x.index == 1)
    assert t_grasp.elapsed_s == pytest.approx(0.0)
    s.run(1.0, 45, 0.9)  # transport
    st = s.run(0.2, 100, 0.0)
    assert not st.done  # open, but not yet for release_hold_s
    st = s.run(0.2, 100, 0.0)
    assert st.done and "opened after transport" in st.last_advance_reason and st.advances == 2
    assert st.instruction == "Place the red cube into the bowl"  # the last subtask stays published


def test_short_close_blip_does_not_advance() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0)
    s = Script(tr)
    s.run(0.5, 100, 0.5)
    s.run(0.2, 40, 0.0)
    st = s.run(2.0, 100, 0.0)
    assert st.index == 0 and st.advances == 0


def test_empty_grasp_policy() -> None:
    # default: a gripper closed on nothing is a missed grasp, the subtask stays "Pick up"
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=ProgressConfig(subtask_timeout_s=None))
    st = Script(tr).run(3.0, 1.0, 0.0)
    assert st.index == 0 and st.advances == 0
    cfg = ProgressConfig(pick_requires_object=False)  # opt in: an empty close advances too
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    st = Script(tr).run(1.0, 1.0, 0.0)
    assert st.index == 1 and "no object detected" in st.last_advance_reason


def _close_ramp(tr: SubtaskProgressTracker, stop_at: float, rate: float = 100.0, seconds: float = 3.0, dt: float = DT):
    """Gripper closing from 100 at `rate` units/s until it stops at `stop_at`; returns the first advance time."""
    t, g = 0.0, 100.0
    while t < seconds:
        t += dt
        g = max(stop_at, g - rate * dt)
        st = tr.update(t, grippers=(100.0, g), joint_velocities=_vel(0.0))
        if st.index == 1:
            return t
    return None


@pytest.mark.parametrize("dt", [0.002, 0.01, 0.02, 0.1])
def test_grasp_fires_only_once_the_gripper_stops_on_an_object(dt) -> None:
    cfg = AT_GRASP
    # an empty close sweeps through 40..80 on its way to ~0: the old rule called that "object in hand"
    assert _close_ramp(SubtaskProgressTracker(PICK_PLACE, 0.0, cfg), stop_at=0.05, dt=dt) is None
    # on the 4 cm cube the sim's gripper stops at ~39.4 (0.606 s into the close at 100 units/s)
    t = _close_ramp(SubtaskProgressTracker(PICK_PLACE, 0.0, cfg), stop_at=39.4, dt=dt)
    t_stop = (100 - 39.4) / 100.0
    assert t is not None and t_stop + cfg.grasp_hold_s - 0.05 <= t <= t_stop + cfg.grasp_hold_s + dt + 1e-9
    # a slow creep (5 units/s) is not "stopped" either
    assert _close_ramp(SubtaskProgressTracker(PICK_PLACE, 0.0, cfg), stop_at=0.0, rate=5.0, seconds=15.0, dt=dt) is None


def test_pick_waits_for_the_lift() -> None:
    # default: "Pick up" ends pick_lift_s after the grasp is detected (the demos end it at the top
    # of the lift); a drop during the lift keeps "Pick up" (the policy retries the pick)
    cfg = ProgressConfig()
    assert cfg.pick_lift_s == pytest.approx(2.0)
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    s = Script(tr)
    s.run(1.0, 100, 0.8)  # approach
    s.run(cfg.grasp_hold_s + 0.1, 45, 0.0)  # grasped: the detector fires, the tracker waits
    assert tr.index == 0 and tr._grasp["right"].grasp(s.t)[0] == "object"
    st = s.run(cfg.pick_lift_s - 0.2, 45, 0.5)  # lifting
    assert st.index == 0
    st = s.run(0.2, 45, 0.5)
    assert st.index == 1 and "object in hand, lifted" in st.last_advance_reason
    adv = next(i for i, x in enumerate(s.log) if x.index == 1)
    t_adv = 1.0 + (adv - int(round(1.0 / DT)) + 1) * DT
    assert t_adv == pytest.approx(1.0 + cfg.grasp_hold_s + cfg.pick_lift_s, abs=2 * DT)
    # dropped during the lift: no advance, and a later grasp + lift still completes the pick
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    s = Script(tr)
    s.run(1.0, 100, 0.8)
    s.run(cfg.grasp_hold_s + 1.0, 45, 0.5)
    st = s.run(2.0, 100, 0.0)  # opened: the cube fell
    assert st.index == 0
    st = s.run(cfg.grasp_hold_s + cfg.pick_lift_s + 0.1, 45, 0.5)
    assert st.index == 1
    # a reading that drifts while held (the object slips or is squeezed: 0.7 units per 0.5 s, past
    # the 2-unit stillness band every ~1.5 s) still completes the pick once the grasp was detected
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    s = Script(tr)
    s.run(1.0, 100, 0.8)
    s.run(cfg.grasp_hold_s + 0.05, 54.0, 0.0)
    g = 54.0
    for _ in range(int(round((cfg.pick_lift_s + 0.1) / (3 * DT)))):
        g -= 0.07 * (3 * DT) / 0.05
        st = s.run(3 * DT, g, 0.5)
    assert st.index == 1, st


def test_a_gripper_stopped_while_opening_is_no_grasp() -> None:
    """Closed on nothing, then opened into an obstacle (the sim's fingers stop at 71-79 against the bowl)."""
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=ProgressConfig(subtask_timeout_s=None, pick_lift_s=0.0))
    s = Script(tr)
    s.run(1.0, 0.0, 0.0)  # empty close: no advance by default
    st = s.run(3.0, 76.0, 0.0)  # opened to 76 and stuck there: still "closed" by the hysteresis
    assert st.index == 0 and st.advances == 0
    st = s.run(1.0, 40.0, 0.0)  # closing again onto something: that is a grasp
    assert st.index == 1 and "object in hand" in st.last_advance_reason


def test_place_needs_a_transport_when_motion_is_reported() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=AT_GRASP)
    s = Script(tr)
    s.run(0.6, 45, 0.0)
    assert tr.index == 1
    st = s.run(1.0, 100, 0.0)  # dropped in place, no carry
    assert st.index == 1 and not st.done
    s.run(0.5, 45, 0.0)  # regrasp
    s.run(0.8, 45, 0.9)  # carry
    st = s.run(0.5, 100, 0.0)
    assert st.done


def test_place_without_motion_signals_needs_only_the_opening() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=AT_GRASP)
    s = Script(tr)
    s.run(0.6, 45, None)
    st = s.run(0.5, 100, None)
    assert st.done


def test_move_push_open_close_advance_when_the_arm_settles() -> None:
    plan = SubtaskPlan("push the box", ("Move arm to the box", "Push the box"), "template")
    tr = SubtaskProgressTracker(plan, now=0.0)
    t = 0.0
    for _ in range(100):  # 2 s still: never moved -> no advance
        t += DT
        st = tr.update(t, grippers=(100, 100), ee_speed=0.0)
    assert st.index == 0
    for speed, dur in ((0.2, 1.0), (0.0, 0.4)):
        for _ in range(int(dur / DT)):
            t += DT
            st = tr.update(t, grippers=(100, 100), ee_speed=speed)
    assert st.index == 0  # settled 0.4 s < settle_s
    for _ in range(10):
        t += DT
        st = tr.update(t, grippers=(100, 100), ee_speed=0.0)
    assert st.index == 1 and "settled" in st.last_advance_reason
    for speed, dur in ((0.15, 1.0), (0.01, 0.6)):
        for _ in range(int(dur / DT)):
            t += DT
            st = tr.update(t, grippers=(100, 100), ee_speed=speed)
    assert st.done


def test_timeout_advances_or_flags() -> None:
    cfg = ProgressConfig(subtask_timeout_s=5.0, on_timeout="advance")
    tr = SubtaskProgressTracker(PICK_PLACE, now=10.0, config=cfg)
    assert tr.update(14.9, grippers=(100, 100)).index == 0
    st = tr.update(15.0, grippers=(100, 100))
    assert st.index == 1 and st.last_advance_reason == "timeout after 5 s"
    cfg = ProgressConfig(subtask_timeout_s=5.0, on_timeout="flag")
    tr = SubtaskProgressTracker(PICK_PLACE, now=10.0, config=cfg)
    st = tr.update(16.0, grippers=(100, 100))
    assert st.index == 0 and st.timed_out and st.to_diagnostics()["timed_out"] == "true"
    plan = SubtaskPlan(PICK_PLACE.instruction, PICK_PLACE.steps, "file:x", (None, 2.0))
    tr = SubtaskProgressTracker(plan, now=0.0, config=ProgressConfig(subtask_timeout_s=100.0))
    tr.advance(1.0)
    assert tr.update(2.9).index == 1 and tr.update(3.0).done


def test_manual_advance_reset_and_diagnostics() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0)
    st = tr.advance(2.0, "operator")
    assert st.index == 1 and st.last_advance_reason == "operator"
    d = tr.update(3.5, grippers=(100, 45)).to_diagnostics()
    assert d == {
        "subtask_index": "1",
        "subtask_count": "2",
        "subtask": "Place the red cube into the bowl",
        "elapsed_s": "1.50",
        "done": "false",
        "timed_out": "false",
        "last_advance_reason": "operator",
        "advances": "1",
        "retries": "0",
    }
    tr.advance(4.0)
    assert tr.status(4.0).done
    tr.reset(5.0)
    st = tr.status(6.0)
    assert st.index == 0 and not st.done and st.elapsed_s == pytest.approx(1.0) and st.last_advance_reason == "reset"


def test_robust_to_clock_jumps_and_bad_values() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=100.0)
    tr.update(101.0, grippers=(100, float("nan")), ee_speed=float("nan"))
    st = tr.update(50.0, grippers=(100, 100))  # sim reset: time went back
    assert st.index == 0 and st.elapsed_s == 0.0
    with pytest.raises(ValueError, match="14 .* or 12"):
        tr.update(51.0, joint_velocities=np.zeros(5))


def test_config_checks() -> None:
    with pytest.raises(ValueError, match="hysteresis"):
        ProgressConfig(gripper_closed_below=95, gripper_open_above=90)
    with pytest.raises(ValueError, match="on_timeout"):
        ProgressConfig(on_timeout="explode")  # type: ignore[arg-type]


def test_with_hand_positions_pick_waits_for_the_hand_to_rise_not_for_the_clock() -> None:
    """The lift rule (pick_lift_m): a policy that grasps and then waits must not be handed
    "Place ..." with the cube still on the table, however long it waits."""
    cfg = ProgressConfig(subtask_timeout_s=None)
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    t, z = 0.0, 0.80

    def run(seconds: float, g: float, dz_per_s: float = 0.0):
        nonlocal t, z
        st = None
        for _ in range(int(round(seconds / DT))):
            t += DT
            z += dz_per_s * DT
            st = tr.update(
                t, grippers=(100.0, g), joint_velocities=_vel(0.0), hand_positions=((0.5, 0.2, 1.0), (0.5, -0.2, z))
            )
        return st

    run(1.0, 100.0, -0.05)  # approach: the hand goes down
    st = run(cfg.grasp_hold_s + cfg.pick_lift_s + 5.0, 54.0)  # grasped (an edge grasp), not lifted
    assert st.index == 0 and tr._grasp["right"].grasp(t)[0] == "object"
    st = run(0.9 * cfg.pick_lift_m / 0.1, 54.0, 0.1)  # 90 % of the lift: still picking
    assert st.index == 0
    st = run(0.2, 54.0, 0.1)
    assert st.index == 1 and "lifted 10 cm" in st.last_advance_reason, st.last_advance_reason
    # a drop resets the reference: the next grasp must lift from where it happens
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    t, z = 0.0, 0.80
    run(1.0, 100.0)
    run(cfg.grasp_hold_s + 0.2, 45.0, 0.08)  # in hand and rising ...
    run(1.0, 100.0, -0.05)  # ... dropped, and back down to 0.8 + 0.056 - 0.05
    st = run(cfg.grasp_hold_s + 0.1, 45.0)  # grasped again, at the new height
    assert st.index == 0
    st = run(cfg.pick_lift_m / 0.1 - 0.1, 45.0, 0.1)
    assert st.index == 0
    st = run(0.3, 45.0, 0.1)
    assert st.index == 1


def test_hand_positions_are_checked_and_missing_ones_fall_back_to_the_clock() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=ProgressConfig())
    with pytest.raises(ValueError, match="hand_positions"):
        tr.update(0.1, grippers=(100.0, 100.0), hand_positions=(1.0, 1.0))
    with pytest.raises(ValueError, match="pick_lift_m"):
        ProgressConfig(pick_lift_m=-0.1)
    # NaN for the holding hand (no arm feedback yet): the time rule decides
    cfg = ProgressConfig(subtask_timeout_s=None)
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
    t = 0.0
    for g, secs in ((100.0, 1.0), (45.0, cfg.grasp_hold_s + cfg.pick_lift_s + 0.1)):
        for _ in range(int(round(secs / DT))):
            t += DT
            st = tr.update(t, grippers=(100.0, g), hand_positions=((0.5, 0.2, 1.0), (0.5, -0.2, float("nan"))))
    assert st.index == 1 and st.last_advance_reason.endswith("(object in hand, lifted)")
    # pick_lift_m=None: the clock decides even with positions (the hand never rises here)
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=ProgressConfig(subtask_timeout_s=None, pick_lift_m=None))
    t = 0.0
    for g, secs in ((100.0, 1.0), (45.0, cfg.grasp_hold_s + cfg.pick_lift_s + 0.1)):
        for _ in range(int(round(secs / DT))):
            t += DT
            st = tr.update(t, grippers=(100.0, g), hand_positions=((0.5, 0.2, 1.0), (0.5, -0.2, 0.8)))
    assert st.index == 1 and st.last_advance_reason.endswith("(object in hand, lifted)")


class Hands:
    """Feeds (right gripper, right hand xyz velocity) segments with hand positions at DT."""

    def __init__(self, cfg: ProgressConfig) -> None:
        self.tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=cfg)
        self.t, self.p = 0.0, np.array([0.5, -0.2, 0.85])

    def run(self, seconds: float, g: float, v=(0.0, 0.0, 0.0)):
        st = None
        for _ in range(int(round(seconds / DT))):
            self.t += DT
            self.p = self.p + np.asarray(v) * DT
            speed = float(np.linalg.norm(v)) * 4.0  # rad/s-ish: moving when the hand moves
            st = self.tr.update(
                self.t, grippers=(100.0, g), joint_velocities=_vel(speed), hand_positions=((0.5, 0.2, 1.0), self.p)
            )
        return st

    def pick(self, g: float = 45.0):
        self.run(1.0, 100.0, (0.0, 0.0, -0.02))  # approach
        self.run(ProgressConfig().grasp_hold_s + 0.1, g)  # grasp
        st = self.run(1.2, g, (0.0, 0.0, 0.1))  # lift 12 cm
        assert st.index == 1, st
        return st


def test_a_release_where_the_object_was_lifted_goes_back_to_pick_up() -> None:
    h = Hands(ProgressConfig(subtask_timeout_s=None))
    h.pick()
    h.run(0.5, 45.0, (0.04, 0.0, -0.1))  # 2 cm sideways, back down
    st = h.run(0.6, 100.0)  # opened: the cube is back where it was
    assert st.index == 0 and st.retries == 1 and h.tr.history[-1][1] == 1
    assert "opened 2 cm from where it lifted the object (dropped)" in h.tr.history[-1][2]
    # the retry: picked again, carried 20 cm, released: a place
    h.pick()
    h.run(1.0, 45.0, (0.0, 0.2, 0.0))
    st = h.run(0.6, 100.0)
    assert st.done and st.retries == 1 and "20 cm from the pick" in st.last_advance_reason


def test_an_object_lost_in_transport_goes_back_to_pick_up_and_the_old_rule_stays_available() -> None:
    h = Hands(ProgressConfig(subtask_timeout_s=None))
    h.pick()
    h.run(0.3, 45.0, (0.0, 0.2, 0.0))
    st = h.run(1.0, 0.0, (0.0, 0.2, 0.0))  # it slipped out: the fingers close on nothing, still moving
    assert st.index == 0 and st.retries == 1 and "object lost" in h.tr.history[-1][2]
    # retry_on_drop=False: the same drop where it was lifted counts as the place (the old monitor)
    h = Hands(ProgressConfig(subtask_timeout_s=None, retry_on_drop=False))
    h.pick()
    h.run(0.5, 45.0, (0.04, 0.0, -0.1))
    st = h.run(0.6, 100.0)
    assert st.done and st.retries == 0


def test_without_hand_positions_a_release_is_a_place_as_before() -> None:
    tr = SubtaskProgressTracker(PICK_PLACE, now=0.0, config=ProgressConfig(subtask_timeout_s=None))
    s = Script(tr)
    s.run(1.0, 100, 0.8)
    s.run(ProgressConfig().grasp_hold_s + ProgressConfig().pick_lift_s + 0.1, 45, 0.5)
    assert tr.index == 1
    s.run(0.5, 45, 0.5)
    st = s.run(0.6, 100, 0.0)
    assert st.done and st.retries == 0 and st.last_advance_reason.endswith("s)")


def test_hand_positions_mark_an_arm_without_feedback_unknown() -> None:
    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.subtasks.progress import hand_positions

    q = np.zeros(14)
    q[7:13] = np.nan  # the right arm has not reported yet
    h = hand_positions(R1LiteKinematics(), q)
    assert np.all(np.isfinite(h[0])) and np.all(np.isnan(h[1]))
    assert h[0, 2] > 0.5  # the left hand at its FK height


DRAWER_TIDY = SubtaskPlan(
    "open the drawer, put the red cube into it and close it",
    ("Open the drawer", "Pick up the red cube", "Place the red cube into the drawer", "Close the drawer"),
    "template",
)


def test_open_and_close_end_when_the_hand_lets_go_of_the_handle_not_when_it_pauses() -> None:
    """The drawer experts' timing: approach, the arm still for ~1.3 s while the gripper closes on
    the handle (motion-then-settling advanced here), the pull, the release."""
    tr = SubtaskProgressTracker(DRAWER_TIDY, now=0.0, config=AT_GRASP)
    s = Script(tr)
    s.run(1.5, 55, 0.8)  # approach with the gripper half open (55: "closed" by the hysteresis)
    st = s.run(1.3, 12, 0.0)  # closing on the bar, the arm standing still
    assert st.index == 0, st.last_advance_reason
    st = s.run(1.0, 12, 0.6)  # pulling the drawer out
    assert st.index == 0
    st = s.run(0.2, 100, 0.0)  # letting go: not yet for release_hold_s
    assert st.index == 0
    st = s.run(0.2, 100, 0.3)
    assert st.index == 1 and "let go" in st.last_advance_reason
    s.run(1.0, 100, 0.8)  # to the cube, grasp, lift, transport, release
    s.run(0.6, 40, 0.0)
    st = s.run(0.3, 40, 0.0)
    assert st.index == 2
    s.run(1.0, 40, 0.9)
    st = s.run(0.5, 100, 0.0)
    assert st.index == 3 and st.instruction == "Close the drawer"
    s.run(1.0, 55, 0.8)  # to the handle again, the arm pausing while it grips
    st = s.run(1.3, 12, 0.0)
    assert not st.done
    s.run(1.0, 12, 0.6)  # push
    st = s.run(0.4, 100, 0.2)
    assert st.done and "let go" in st.last_advance_reason


def test_open_without_gripper_readings_or_with_the_rule_off_waits_for_the_arm_to_settle() -> None:
    plan = SubtaskPlan("open the drawer", ("Move arm to the drawer handle", "Open the drawer"), "template")
    for cfg, grippers in ((ProgressConfig(), None), (ProgressConfig(open_close_by_grasp=False), (100, 100))):
        tr = SubtaskProgressTracker(plan, now=0.0, config=cfg)
        t, st = 0.0, None
        for speed, dur in ((0.2, 1.0), (0.0, 0.6), (0.2, 1.0), (0.0, 0.6)):
            for _ in range(int(dur / DT)):
                t += DT
                st = tr.update(t, grippers=grippers, ee_speed=speed)
        assert st.done and "settled" in st.last_advance_reason
