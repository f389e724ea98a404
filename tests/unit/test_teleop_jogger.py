"""CartesianJogger + keymap: each key moves the hand the way the help screen says (checked by FK),
and no key sequence can take the command outside the joint limits, the speed and acceleration
limits, or the workspace box. Time is synthetic (the jogger takes `now`)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from atomvla_core.robot import load_joint_limits
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.robot.spec import GRIPPER_CLOSED, GRIPPER_OPEN, arm_slice, gripper_index, home_position
from atomvla_core.teleop import CartesianJogger, JogConfig, decode_key, help_lines
from atomvla_core.teleop.keymap import AXIS_NAMES, EVENT_KEYS, JOG_KEYS, RECORD_KEYS

KIN = R1LiteKinematics()
LIM = load_joint_limits()
CFG = JogConfig()
DT = CFG.dt


def _hold(jog: CartesianJogger, key: str, seconds: float, t: float, settle: float = 0.6) -> float:
    """Hold a key (auto-repeat every 30 ms) for `seconds`, then let the hand come to rest."""
    action = decode_key(key)
    next_press = t
    end = t + seconds
    while t < end:
        if t >= next_press:
            jog.press(action, t)
            next_press += 0.03
        jog.step(t)
        t += DT
    for _ in range(int(settle / DT)):
        jog.step(t)
        t += DT
    return t


def test_the_help_screen_names_every_jog_key_and_axis():
    text = "\n".join(help_lines())
    for axis in range(6):  # each axis appears as "[plus/minus] what", the keys as the table binds them
        plus = next(k for k, j in JOG_KEYS.items() if (j.axis, j.sign) == (axis, 1))
        minus = next(k for k, j in JOG_KEYS.items() if (j.axis, j.sign) == (axis, -1))
        assert f"[{plus}/{minus}]" in text
    for key in ("g", "tab", "h", "p", "-", "=", "s", "space", "f", "d", "q"):
        assert key in text
    assert len(AXIS_NAMES) == 6
    # the jog keys never shadow the recording keys of `atomvla record`
    assert not set(JOG_KEYS) & set(RECORD_KEYS) and not set(EVENT_KEYS) & set(RECORD_KEYS)
    assert decode_key("s", recording=False) is None and decode_key("q", recording=False) == "quit"


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("key", sorted(JOG_KEYS))
def test_each_key_moves_the_hand_along_its_axis(side, key):
    jog = CartesianJogger(home_position(), active=side)
    before = jog.hand_pose()
    _hold(jog, key, 0.5, 0.0)
    after = jog.hand_pose()
    j = JOG_KEYS[key]
    move = after[:3, 3] - before[:3, 3]
    turn = pin.log3(after[:3, :3] @ before[:3, :3].T)  # rotation vector in base_link axes
    if j.axis < 3:
        along = j.sign * move[j.axis]
        assert along > 0.015, f"{key!r} ({AXIS_NAMES[j.axis]}) moved {move} m"
        assert np.linalg.norm(np.delete(move, j.axis)) < 0.1 * along
        assert np.linalg.norm(turn) < 0.02
    else:
        about = j.sign * turn[j.axis - 3]
        assert about > 0.08, f"{key!r} ({AXIS_NAMES[j.axis]}) turned {turn} rad"
        assert np.linalg.norm(np.delete(turn, j.axis - 3)) < 0.1 * about
        assert np.linalg.norm(move) < 0.005  # about the grasp centre
    # the other arm did not move
    other = "right" if side == "left" else "left"
    np.testing.assert_allclose(jog.q[arm_slice(other)], home_position()[arm_slice(other)], atol=1e-12)


def test_speed_keys_scale_the_distance_of_one_press():
    def dist(presses: str) -> float:
        jog = CartesianJogger(home_position())
        for k in presses:
            jog.press(decode_key(k), 0.0)
        before = jog.hand_pose()[:3, 3]
        _hold(jog, "o", 0.3, 0.0)
        return float(np.linalg.norm(jog.hand_pose()[:3, 3] - before))

    slow, normal, fast = dist("--"), dist(""), dist("=")
    assert slow < 0.6 * normal < 0.6 * fast
    assert CartesianJogger(home_position()).status(0.0).speed_scale == CFG.speed_scales[CFG.speed_index]


def test_gripper_toggle_and_switch_arm_and_home():
    jog = CartesianJogger(home_position())
    t = 0.0
    jog.press(decode_key("g"), t)
    states = []
    for _ in range(100):
        q = jog.step(t)
        states.append(q[gripper_index("left")])
        t += DT
    assert states[-1] == GRIPPER_CLOSED and jog.status(t).grippers["left"] == "closed"
    rate = np.abs(np.diff(states)) / DT
    assert rate.max() <= CFG.limit_fraction * LIM.max_velocity[gripper_index("left")] + 1e-9
    jog.press(decode_key("\t"), t)
    assert jog.status(t).active == "right"
    right_before = jog.q[arm_slice("right")].copy()
    left_before = jog.q[arm_slice("left")].copy()
    t = _hold(jog, "i", 0.5, t)
    assert np.abs(jog.q[arm_slice("right")] - right_before).max() > 0.01
    np.testing.assert_array_equal(jog.q[arm_slice("left")], left_before)
    assert jog.q[gripper_index("left")] == GRIPPER_CLOSED  # the inactive gripper holds
    jog.press(decode_key("h"), t)
    for _ in range(200):
        jog.step(t)
        t += DT
    np.testing.assert_allclose(jog.q[arm_slice("right")], home_position()[arm_slice("right")], atol=1e-9)
    assert not jog.status(t).homing
    jog.press(decode_key("g"), t)  # left closed, active right: toggles the right gripper
    for _ in range(100):
        jog.step(t)
        t += DT
    assert jog.q[gripper_index("right")] == GRIPPER_CLOSED and jog.q[gripper_index("left")] == GRIPPER_CLOSED
    jog.press(decode_key("g"), t)
    for _ in range(100):
        jog.step(t)
        t += DT
    assert jog.q[gripper_index("right")] == GRIPPER_OPEN


@pytest.mark.parametrize("side", ["left", "right"])
def test_ready_turns_the_hand_down_over_the_table_and_jogging_goes_on_from_there(side):
    jog = CartesianJogger(home_position(), active=side)
    t = _hold(jog, "p", 0.05, 0.0, settle=6.0)
    H = jog.hand_pose()
    x, y, z = CFG.ready_xyz
    np.testing.assert_allclose(H[:3, 3], [x, y if side == "left" else -y, z], atol=2e-3)
    assert H[:3, 0] @ np.array([0.0, 0.0, -1.0]) > 0.999  # approach axis straight down
    assert not jog.status(t).homing
    z0 = H[2, 3]
    _hold(jog, "o", 1.0, t)  # from the ready pose the hand goes down towards the table
    assert jog.hand_pose()[2, 3] < z0 - 0.04 and jog.ik_failures == 0


def test_an_unreachable_goal_holds_the_arm_and_says_why():
    # a box far larger than the arm's reach: only the IK can stop the hand
    cfg = dataclasses.replace(CFG, workspace_min=(-3.0, -3.0, -3.0), workspace_max=(3.0, 3.0, 3.0))
    jog = CartesianJogger(home_position(), cfg)
    t = _hold(jog, "i", 12.0, 0.0)  # 0.7 m forward: beyond reach
    assert jog.ik_failures > 0
    assert any("IK" in w for w in jog.status(t - 0.5).warnings)
    q_stuck = jog.q.copy()
    assert np.all(LIM.within(q_stuck))
    t = _hold(jog, "i", 1.0, t)
    np.testing.assert_allclose(jog.q, q_stuck, atol=1e-6)  # it holds
    t = _hold(jog, "k", 0.5, t)  # and comes back on the opposite key
    assert jog.hand_pose()[0, 3] < KIN.pose("left_grasp", q_stuck)[0, 3] - 0.01


def test_the_workspace_box_stops_the_hand_and_warns():
    jog = CartesianJogger(home_position())
    t = _hold(jog, "u", 3.0, 0.0, settle=0.2)  # up: z 1.21 -> the box's top at 1.30
    z = jog.hand_pose()[2, 3]
    assert z == pytest.approx(CFG.workspace_max[2], abs=2e-3)
    assert jog.box_clamps > 0
    assert any("workspace box: z" in w for w in jog.status(t).warnings)


keys = st.sampled_from(sorted(JOG_KEYS) + ["g", "\t", "-", "=", "h", "p"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    first=st.tuples(st.sampled_from(sorted(JOG_KEYS)), st.integers(5, 40)),
    presses=st.lists(st.tuples(keys, st.integers(1, 40)), min_size=2, max_size=25),
    fast=st.booleans(),
)
# CI found this one: home interrupted by a jog while the joint-space move bowed 0.6 mm above the
# box; the jog goal then started outside it
@example(first=("u", 14), presses=[("K", 6), ("h", 3), ("I", 1)], fast=True)
# and this one: home from a raised, turned hand; the joint-space path bowed 2.4 cm above the box
# (home / ready are joint-space moves: the box bounds jogs, JogConfig.box_overshoot_m)
@example(first=("u", 10), presses=[("J", 19), ("J", 40), ("h", 1)], fast=True)
# and these two (a full run's random draw): a jog that took over from home while its path bowed
# 2 cm past the box front; the wrist braking less than its limit needed because the arm's
# acceleration budget was scaled down for a faster-changing joint (jogger._slew)
@example(
    first=("J", 24), presses=[("l", 18), ("o", 17), ("l", 18), ("l", 38), ("h", 9), ("h", 19), ("I", 1)], fast=True
)
@example(
    first=("J", 6),
    presses=[("U", 24), ("J", 4), ("O", 12), ("g", 39), ("l", 31), ("I", 9), ("l", 17), ("K", 11), ("o", 3), ("L", 33)]
    + [("L", 5), ("o", 19), ("p", 2), ("l", 31), ("g", 40), ("J", 6), ("J", 14), ("p", 9), ("l", 39), ("U", 23)]
    + [("h", 20), ("l", 31), ("U", 24), ("L", 17)],
    fast=True,
)
def test_no_key_sequence_breaks_the_limits_or_leaves_the_box(first, presses, fast):
    presses = [first, *presses]  # at least one held jog key: every example moves an arm
    jog = CartesianJogger(home_position())
    if fast:
        jog.press(decode_key("="), 0.0)
    vmax = CFG.limit_fraction * LIM.max_velocity
    amax = CFG.limit_fraction * LIM.max_acceleration
    lo, hi = np.asarray(CFG.workspace_min), np.asarray(CFG.workspace_max)
    t, qs, goals = 0.0, [jog.q.copy()], []
    joint_move = [[False, False]]  # per step and side: on a home / ready move
    for key, repeats in presses:
        for _ in range(repeats):  # a held key: a press every 2 steps
            jog.press(decode_key(key), t)
            for _ in range(2):
                joint_move.append([jog.in_joint_move(s) for s in ("left", "right")])
                qs.append(jog.step(t))
                goals.append([jog.goal[s][:3, 3].copy() for s in ("left", "right")])
                t += DT
    for _ in range(60):
        joint_move.append([jog.in_joint_move(s) for s in ("left", "right")])
        qs.append(jog.step(t))
        t += DT
    q = np.asarray(qs)
    v = np.diff(q, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    assert np.all(q >= LIM.lower - 1e-9) and np.all(q <= LIM.upper + 1e-9)
    assert np.all(np.abs(v) <= vmax * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(a) <= amax * (1 + 1e-6) + 1e-6)
    goals = np.asarray(goals)  # (T, 2, 3)
    for i, side in enumerate(("left", "right")):
        start = KIN.pose(f"{side}_grasp", q[0])[:3, 3]
        lo_s, hi_s = np.minimum(lo, start), np.maximum(hi, start)
        # the goal: inside the box (or no further out than where the hand started) exactly
        assert np.all(goals[:, i] >= lo_s - 1e-9) and np.all(goals[:, i] <= hi_s + 1e-9)
        # the commanded hand, while jogging: within the documented overshoot of the box, or of
        # where the jog took over (a home / ready move is joint space, bounded by the joint limits
        # checked above; it may bow out of the box, and a jog that interrupts it pulls the hand back)
        moving_jointwise = np.asarray(joint_move)[:, i]
        tol = CFG.box_overshoot_m
        lo_k, hi_k = lo_s, hi_s
        for k in range(1, len(q)):
            if moving_jointwise[k]:
                continue
            if moving_jointwise[k - 1]:  # the jog took over from a joint move at q[k - 1]
                took_over = KIN.pose(f"{side}_grasp", q[k - 1])[:3, 3]
                lo_k, hi_k = np.minimum(lo_s, took_over), np.maximum(hi_s, took_over)
            hand = KIN.pose(f"{side}_grasp", q[k])[:3, 3]
            assert np.all(hand >= lo_k - tol) and np.all(hand <= hi_k + tol), (k, hand)
    # the example exercised the jogger: the arms moved
    assert np.abs(v[:, :6]).max() + np.abs(v[:, 7:13]).max() > 0.05


# ---- gamepad (through the evdev event layer: no /dev/uinput in this container)
def _pad():
    from atomvla_core.teleop.gamepad import ABS_HAT0X, ABS_HAT0Y, ABS_RX, ABS_RY, ABS_X, ABS_Y, AxisRange, GamepadState

    stick = AxisRange(-32768, 32767, flat=128)
    return GamepadState(
        {
            ABS_X: stick,
            ABS_Y: stick,
            ABS_RX: stick,
            ABS_RY: stick,
            ABS_HAT0X: AxisRange(-1, 1),
            ABS_HAT0Y: AxisRange(-1, 1),
        }
    )


@pytest.mark.parametrize(
    "code,value,axis,sign",
    [
        (1, -32768, 0, +1),
        (1, 32767, 0, -1),
        (0, -32768, 1, +1),
        (4, -32768, 2, +1),
        (4, 32767, 2, -1),
        (3, -32768, 5, +1),
        (17, -1, 4, +1),
        (16, 1, 3, +1),
    ],
)
def test_each_gamepad_axis_moves_the_hand_as_documented(code, value, axis, sign):
    from evdev import InputEvent, ecodes

    pad = _pad()
    ev = InputEvent(0, 0, ecodes.EV_ABS, code, value)  # the library's own event type
    assert pad.apply(ev.type, ev.code, ev.value) == []
    twist = pad.twist()
    assert twist[axis] == pytest.approx(sign, abs=1e-3) and np.count_nonzero(twist) == 1
    jog = CartesianJogger(home_position())
    jog.press(decode_key("p"), 0.0)
    t = 0.0
    for _ in range(300):  # to the ready pose, where every axis has room
        jog.step(t)
        t += DT
    before = jog.hand_pose()
    for _ in range(25):  # the console renews the twist every loop
        jog.set_twist(pad.twist(), t, hold_s=0.3)
        jog.step(t)
        t += DT
    pad.apply(ecodes.EV_ABS, code, 0)  # stick released: centred
    for _ in range(40):
        jog.set_twist(pad.twist(), t, hold_s=0.3)
        jog.step(t)
        t += DT
    after = jog.hand_pose()
    if axis < 3:
        assert sign * (after[axis, 3] - before[axis, 3]) > 0.01
    else:
        assert sign * pin.log3(after[:3, :3] @ before[:3, :3].T)[axis - 3] > 0.05
    assert not jog.status(t).moving  # centred stick: stopped


def test_gamepad_deadzone_buttons_and_a_lost_device():
    from atomvla_core.teleop.gamepad import BTN_SOUTH, BTN_START, EV_ABS, EV_KEY, GamepadReader

    pad = _pad()
    pad.apply(EV_ABS, 0, 100)  # inside the device's flat: no motion
    assert not np.any(pad.twist())
    pad.apply(EV_ABS, 0, 16384)  # half right: -y at about half speed
    assert -0.55 < pad.twist()[1] < -0.45
    assert pad.apply(EV_KEY, BTN_SOUTH, 1) == ["gripper_toggle"] and pad.apply(EV_KEY, BTN_SOUTH, 0) == []
    assert pad.apply(EV_KEY, BTN_START, 1) == ["start"]
    # a device path that does not exist: no motion, and the reason to show on screen
    reader = GamepadReader("/dev/input/event_missing").start()
    try:
        for _ in range(50):
            twist, actions, problem = reader.poll()
            if problem and "event_missing" in problem:
                break
            time.sleep(0.05)
        assert problem is not None and "event_missing" in problem and "holding" in problem
        assert not np.any(twist) and actions == []
    finally:
        reader.close()


# ---- SpaceMouse (through pyspacemouse's own HID report parser: no device here)
def _report(x=0, y=0, z=0, a=0, b=0, c=0) -> bytes:
    """A SpaceMouse Wireless motion report (channel 1, six little-endian int16)."""
    import struct

    return bytes([1]) + struct.pack("<6h", x, y, z, a, b, c)


@pytest.mark.parametrize("axis", range(6))
def test_each_spacemouse_axis_is_the_same_twist_axis_and_moves_the_hand(axis):
    from pyspacemouse import AxisConvention, SpaceMouseDevice, apply_axis_convention, get_device_specs

    from atomvla_core.teleop.spacemouse import AXES, ButtonEdges, twist_of

    info = apply_axis_convention(get_device_specs()["SpaceMouseWireless"], AxisConvention.ROS)
    dev = SpaceMouseDevice(info)
    # find the raw report that pushes the cap along +AXES[axis] in the ROS convention
    for sign in (1, -1):
        for slot in range(6):
            raw = [0] * 6
            raw[slot] = sign * 300
            dev._process(_report(*raw))
            v = twist_of(dev.state)
            if v[axis] > 0.5 and np.count_nonzero(v) == 1:
                break
        else:
            continue
        break
    else:
        pytest.fail(f"no HID report moves the twist along {AXES[axis]}")
    jog = CartesianJogger(home_position())
    jog.press(decode_key("p"), 0.0)
    t = 0.0
    for _ in range(300):
        jog.step(t)
        t += DT
    before = jog.hand_pose()
    for _ in range(25):
        jog.set_twist(twist_of(dev.state), t, hold_s=0.3)
        jog.step(t)
        t += DT
    dev._process(_report())  # cap released
    assert not np.any(twist_of(dev.state))
    for _ in range(40):
        jog.set_twist(twist_of(dev.state), t, hold_s=0.3)
        jog.step(t)
        t += DT
    after = jog.hand_pose()
    if axis < 3:
        assert after[axis, 3] - before[axis, 3] > 0.01
    else:
        assert pin.log3(after[:3, :3] @ before[:3, :3].T)[axis - 3] > 0.05
    assert not jog.status(t).moving
    edges = ButtonEdges()
    assert edges([1, 0]) == ["gripper_toggle"] and edges([1, 0]) == [] and edges([0, 1]) == ["switch_arm"]
