"""SafetyEnvelope: each kind of bad chunk is refused as a whole, with its own reason and message."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.control import (
    ActionChunk,
    ChunkRejected,
    ChunkStreamer,
    RejectReason,
    SafetyConfig,
    SafetyEnvelope,
    StreamerConfig,
)
from atomvla_core.robot import JOINT_NAMES, LEFT_GRIPPER, home_position, load_joint_limits

LIM = load_joint_limits()
NOW = 10.0
DT = 1 / 15


def good(n: int = 10, stamp: float = NOW - 0.1) -> ActionChunk:
    q = home_position() + np.outer(np.linspace(0, 0.1, n), np.r_[np.ones(6), 0, np.ones(6), 0])
    return ActionChunk.uniform(q, stamp, DT)


def with_positions(q: np.ndarray, stamp: float = NOW - 0.1, names=JOINT_NAMES) -> ActionChunk:
    return ActionChunk.uniform(q, stamp, DT, names)


def _nan() -> ActionChunk:
    q = np.array(good().positions)
    q[4, 9] = np.nan
    return with_positions(q)


def _inf() -> ActionChunk:
    q = np.array(good().positions)
    q[0, 0] = np.inf
    return with_positions(q)


def _out_of_range() -> ActionChunk:
    q = np.array(good().positions)
    q[7, 2] = LIM.upper[2] + 0.01
    return with_positions(q)


def _gripper_out_of_range() -> ActionChunk:
    q = np.array(good().positions)
    q[:, LEFT_GRIPPER] = 100.5
    return with_positions(q)


def _step_velocity() -> ActionChunk:
    q = np.array(good().positions)
    q[5:, 3] += 0.4  # 0.4 rad in 1/15 s = 6 rad/s on a 2.5 rad/s joint
    return with_positions(q)


def _jump() -> ActionChunk:
    return with_positions(np.array(good().positions) + np.r_[0.5, np.zeros(13)])


def _bad_times() -> ActionChunk:
    c = good()
    return ActionChunk(c.positions, c.stamp, np.r_[0.0, 0.1, 0.1, np.arange(3, 10) * 0.1], c.joint_names)


CASES = {
    "names_order": (
        lambda: with_positions(good().positions, names=tuple(reversed(JOINT_NAMES))),
        RejectReason.JOINT_NAMES,
        "index 0",
    ),
    "names_missing": (
        lambda: with_positions(good().positions[:, :13], names=JOINT_NAMES[:13]),
        RejectReason.JOINT_NAMES,
        "got 13",
    ),
    "shape": (lambda: with_positions(good().positions[:, :13]), RejectReason.SHAPE, "N x 14"),
    "times_mismatch": (
        lambda: ActionChunk(good().positions, NOW, np.arange(3) * DT),
        RejectReason.SHAPE,
        "10 points but 3",
    ),
    "empty": (lambda: with_positions(np.zeros((0, 14))), RejectReason.EMPTY, "no points"),
    "nan": (_nan, RejectReason.NON_FINITE, "step 4 joint 'right_arm_joint3'"),
    "inf": (_inf, RejectReason.NON_FINITE, "left_arm_joint1"),
    "nan_stamp": (lambda: good(stamp=float("nan")), RejectReason.NON_FINITE, "stamp"),
    "timing": (_bad_times, RejectReason.TIMING, "increase strictly"),
    "stale": (lambda: good(stamp=NOW - 5.0), RejectReason.STALE, "ended"),
    "future": (lambda: good(stamp=NOW + 2.0), RejectReason.FUTURE_STAMP, "in the future"),
    "out_of_range": (_out_of_range, RejectReason.OUT_OF_RANGE, "left_arm_joint3"),
    "gripper_out_of_range": (_gripper_out_of_range, RejectReason.OUT_OF_RANGE, "left_gripper"),
    "step_velocity": (_step_velocity, RejectReason.STEP_VELOCITY, "left_arm_joint4"),
    "jump": (_jump, RejectReason.JUMP, "left_arm_joint1"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_chunk_is_rejected_with_its_reason_and_counted(case):
    make, reason, text = CASES[case]
    s = ChunkStreamer(home_position(), NOW)
    with pytest.raises(ChunkRejected) as e:
        s.submit(make(), NOW)
    assert e.value.reason == reason
    assert text in str(e.value) and reason.value in str(e.value)
    assert s.rejections == {reason.value: 1}
    assert s.status().accepted == 0
    # Nothing moved: the streamer still holds the start pose.
    for k in range(1, 20):
        s.step(NOW + k * 0.01)
    np.testing.assert_array_equal(s.command, home_position())


def test_out_of_order_and_duplicate_stamps_are_rejected():
    s = ChunkStreamer(home_position(), NOW)
    s.submit(good(stamp=NOW - 0.1), NOW)
    for stamp, reason in ((NOW - 0.1, RejectReason.DUPLICATE_STAMP), (NOW - 0.2, RejectReason.OUT_OF_ORDER)):
        with pytest.raises(ChunkRejected) as e:
            s.submit(good(stamp=stamp), NOW)
        assert e.value.reason == reason
    s.submit(good(stamp=NOW - 0.05), NOW)  # newer: fine
    assert s.rejections == {"duplicate_stamp": 1, "out_of_order": 1}
    assert s.status().accepted == 2


def test_gripper_jumps_and_fast_gripper_steps_are_legal():
    # Binary grasp outputs go 0 -> 100 in one step; the gripper is rate limited, not refused.
    q = np.array(good().positions)
    q[3:, LEFT_GRIPPER] = 0.0
    s = ChunkStreamer(home_position(), NOW)
    s.submit(with_positions(q), NOW)
    assert s.status().accepted == 1


def test_target_in_the_margin_band_is_moved_onto_the_margin_not_refused():
    env = SafetyEnvelope(SafetyConfig(position_margin=0.05))
    q = np.tile(home_position(), (3, 1))
    q[:, 1] = LIM.lower[1] + 0.02  # between the joint limit and the margin
    cmd = q[0].copy()
    ref = env.validate(with_positions(q), NOW, cmd, None, 0.2)
    assert ref.positions[0, 1] == pytest.approx(LIM.lower[1] + 0.05)


def test_limit_scale_scales_following_but_not_stopping():
    env = SafetyEnvelope(SafetyConfig(limit_scale=0.5))
    np.testing.assert_allclose(env.following.max_velocity, 0.5 * LIM.max_velocity)
    np.testing.assert_allclose(env.following.max_jerk, 0.5 * LIM.max_jerk)
    np.testing.assert_allclose(env.stopping.max_acceleration, LIM.max_acceleration)


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"limit_scale": 1.5}, "limit_scale"),
        ({"limit_scale": 0.0}, "limit_scale"),
        ({"position_margin": -0.1}, "margin"),
        ({"max_jump": 0.0}, "max_jump"),
        ({"tracking_error_cycles": 0}, "tracking_error_cycles"),
    ],
)
def test_bad_safety_config_is_refused(kwargs, text):
    with pytest.raises(ValueError, match=text):
        SafetyConfig(**kwargs)


def test_margin_too_large_for_a_joint_is_refused():
    with pytest.raises(ValueError, match="no room"):
        SafetyEnvelope(SafetyConfig(position_margin=2.0))


@pytest.mark.parametrize(
    "kwargs",
    [{"control_period": 0.0}, {"lookahead": -0.1}, {"chunk_timeout": 0.0}, {"gripper_binarize_threshold": 100.0}],
)
def test_bad_streamer_config_is_refused(kwargs):
    with pytest.raises(ValueError):
        StreamerConfig(**kwargs)


def test_initial_position_must_be_14_finite_values():
    with pytest.raises(ValueError, match="14 finite"):
        ChunkStreamer(np.zeros(13), 0.0)
    q = home_position()
    q[2] = np.nan
    with pytest.raises(ValueError, match="14 finite"):
        ChunkStreamer(q, 0.0)


def test_reachable_target_stops_inside_the_limits():
    env = SafetyEnvelope()
    p = env.upper.copy()
    p_in, v = env.reachable_target(p + 0.1, np.full(14, 10.0), env.following)
    np.testing.assert_array_equal(p_in, env.upper)  # clipped onto the margin
    np.testing.assert_array_equal(v, np.zeros(14))  # and no speed towards the limit left
    _, v_away = env.reachable_target(p, np.full(14, -1e3), env.following)
    np.testing.assert_allclose(v_away, -env.following.max_velocity)  # away from it: full speed


def test_empty_message_is_empty_even_without_joint_names():
    s = ChunkStreamer(home_position(), NOW)
    with pytest.raises(ChunkRejected) as e:
        s.submit(ActionChunk(np.zeros((0, 0)), NOW, np.zeros(0), ()), NOW)
    assert e.value.reason == RejectReason.EMPTY
