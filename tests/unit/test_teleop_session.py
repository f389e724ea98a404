"""TeleopSession: nothing commanded before feedback or after an e-stop, a feedback gap pauses and
resumes from rest (or from the fresh feedback when the robot moved), bad feedback and internal
errors are counted instead of crashing the loop. Synthetic clock."""

from __future__ import annotations

import numpy as np

from atomvla_core.robot.spec import home_position
from atomvla_core.teleop import decode_key
from atomvla_core.teleop.jogger import JogConfig
from atomvla_core.teleop.session import PARTS, TeleopSession

DT = JogConfig().dt


def _feed(ses: TeleopSession, q: np.ndarray, now: float) -> None:
    ses.feedback("arm_left", q[0:6], now)
    ses.feedback("arm_right", q[7:13], now)
    ses.feedback("gripper_left", [q[6]], now)
    ses.feedback("gripper_right", [q[13]], now)


def test_commands_start_with_feedback_stop_on_a_gap_and_resume_from_rest():
    ses = TeleopSession()
    q = home_position()
    t = 0.0
    assert ses.step(t) is None and sorted(ses.stale_parts(t)) == sorted(PARTS)
    ses.feedback("arm_left", q[0:6], t)
    assert ses.step(t) is None  # three parts still missing
    _feed(ses, q, t)
    cmd = ses.step(t)
    np.testing.assert_allclose(cmd, q)  # starts where the robot is
    moved = []
    for _ in range(40):  # jog up; feedback follows the command
        ses.press(decode_key("u"), t)
        cmd = ses.step(t)
        _feed(ses, cmd, t)
        moved.append(cmd)
        t += DT
    assert np.abs(moved[-1] - q).max() > 0.01
    v_before = ses.jogger.v.copy()
    assert np.abs(v_before).max() > 0
    t += 1.0  # feedback stops for a second
    assert ses.step(t) is None and ses.counts["feedback_lost"] == 1
    assert not ses.press(decode_key("u"), t)  # input is refused while paused
    _feed(ses, moved[-1], t)  # back, the robot where the command left it
    cmd = ses.step(t)
    assert ses.counts["resynced"] == 0
    # from rest: the first step after the gap is at most one acceleration step
    amax = JogConfig().limit_fraction * ses.jogger.limits.max_acceleration
    assert np.all(np.abs(cmd - moved[-1]) <= amax * DT * DT + 1e-12)
    t += 1.0
    ses.step(t)
    far = moved[-1].copy()
    far[0] += 0.3  # it moved while we were away
    _feed(ses, far, t)
    np.testing.assert_allclose(ses.step(t), far)  # starts over from the fresh feedback
    assert ses.counts["resynced"] == 1


def test_estop_latches_and_bad_feedback_is_counted():
    ses = TeleopSession()
    q = home_position()
    _feed(ses, q, 0.0)
    assert ses.step(0.0) is not None
    assert not ses.feedback("arm_left", [np.nan] * 6, 0.0) and not ses.feedback("arm_left", [0.1, 0.2], 0.0)
    assert ses.counts["bad_feedback"] == 2
    ses.estop()
    for k in range(10):
        _feed(ses, q, k * DT)
        assert ses.step(k * DT) is None
    assert not ses.press(decode_key("u"), 0.5) and ses.estopped


def test_an_exception_in_the_jogger_pauses_and_is_reported():
    ses = TeleopSession()
    q = home_position()
    _feed(ses, q, 0.0)
    ses.step(0.0)

    def boom(now):
        raise RuntimeError("simulated bug")

    ses.jogger.step = boom
    assert ses.step(DT) is None
    assert ses.counts["internal_errors"] == 1 and "simulated bug" in ses.last_error
    _feed(ses, q, 2 * DT)
    np.testing.assert_allclose(ses.step(2 * DT), q)  # a fresh jogger from the feedback
