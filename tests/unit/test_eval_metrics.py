"""Evaluation metrics on hand-built inputs: every expected number is worked out in the test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.eval.metrics import (
    BoundaryJumps,
    GripperAgreement,
    HorizonErrors,
    latency_summary,
    subtask_agreement,
    wilson_interval,
)

N = 4


def test_horizon_errors_by_hand():
    e = HorizonErrors(N)
    target = np.zeros((N, 14))
    pred = np.zeros((N, 14))
    pred[:, 0] = [0.1, 0.2, 0.3, 0.4]  # left_arm_joint1 error grows with the step
    pred[:, 6] = 10.0  # left gripper off by 10 everywhere
    e.add(pred, target, np.array([True, True, True, True]))
    pred2 = np.zeros((N, 14))
    pred2[:, 0] = -0.3  # second chunk: constant -0.3, last two steps past the end of the recording
    e.add(pred2, target, np.array([True, True, False, False]))
    mae, rmse = e.mae(), e.rmse()
    assert e.count.tolist() == [2, 2, 1, 1]
    assert mae[:, 0] == pytest.approx([(0.1 + 0.3) / 2, (0.2 + 0.3) / 2, 0.3, 0.4])
    assert rmse[:, 0] == pytest.approx([math.sqrt((0.01 + 0.09) / 2), math.sqrt((0.04 + 0.09) / 2), 0.3, 0.4])
    assert mae[:, 6] == pytest.approx([5.0, 5.0, 10.0, 10.0])  # second chunk's gripper was exact
    s = e.summary()
    # joint 0 over all 6 valid targets: (0.1+0.2+0.3+0.4+0.3+0.3)/6
    assert s["per_joint"]["left_arm_joint1"]["mae"] == pytest.approx(1.6 / 6)
    # arm MAE: the only arm error is joint 0, spread over 12 arm joints
    assert s["arm_mae_rad"] == pytest.approx(1.6 / 6 / 12)
    assert s["gripper_mae"] == pytest.approx(40.0 / 6 / 2)  # 4 x 10 on the left, nothing on the right
    assert s["targets_per_step"] == [2, 2, 1, 1]


def test_horizon_errors_merge_equals_one_accumulator():
    rng = np.random.default_rng(1)
    chunks = [(rng.normal(size=(N, 14)), rng.normal(size=(N, 14)), rng.random(N) > 0.3) for _ in range(6)]
    one, a, b = HorizonErrors(N), HorizonErrors(N), HorizonErrors(N)
    for k, (p, t, v) in enumerate(chunks):
        one.add(p, t, v)
        (a if k < 3 else b).add(p, t, v)
    a.merge(b)
    np.testing.assert_allclose(a.mae(), one.mae())
    np.testing.assert_allclose(a.rmse(), one.rmse())


def test_gripper_agreement_by_hand():
    g = GripperAgreement(2, threshold=50.0)
    pred = np.zeros((2, 14))
    target = np.zeros((2, 14))
    pred[:, 6], target[:, 6] = [70, 20], [100, 100]  # left: open/open agree, closed/open disagree
    pred[:, 13], target[:, 13] = [50, 49.9], [0, 0]  # right: 50 counts as open -> disagree, 49.9 agrees
    g.add(pred, target, np.array([True, True]))
    s = g.summary()
    assert s["left"] == 0.5 and s["right"] == 0.5 and s["overall"] == 0.5
    assert s["per_step"] == [0.5, 0.5]  # step 0: left agrees, right not; step 1: left not, right agrees
    assert s["pairs"] == 4


def _ramp_chunks(K: int, n: int) -> np.ndarray:
    """Chunk k, step i = 10 k + i on every joint."""
    return (10.0 * np.arange(K)[:, None, None] + np.arange(n)[None, :, None]) * np.ones((1, 1, 14))


@pytest.mark.parametrize("stride,jump,overlap", [(1, 9.0, 9.0), (3, 7.0, 7.0), (4, 7.0, None), (6, 7.0, None)])
def test_boundary_jumps_by_hand(stride, jump, overlap):
    # chunks predicted `stride` frames apart; new chunk starts at 10(k+1), old chunk is at 10k + min(s, N-1)
    b = BoundaryJumps()
    b.add_sequence(_ramp_chunks(5, N), np.arange(5) * stride)
    s = b.summary()
    assert s["boundaries"] == 4
    assert s["arm_jump_rad"]["mean"] == pytest.approx(jump)
    assert s["arm_jump_rad"]["max"] == pytest.approx(jump)
    assert s["arm_within_chunk_step_rad"]["mean"] == pytest.approx(1.0)
    assert s["arm_jump_to_step_ratio"] == pytest.approx(jump)
    if overlap is None:
        assert s["arm_overlap_discrepancy_rad"]["mean"] is None  # no common step when s >= N
    else:
        assert s["arm_overlap_discrepancy_rad"]["mean"] == pytest.approx(overlap)


def test_boundary_jump_is_zero_for_a_consistent_policy():
    # Every chunk samples the same trajectory q(t) = 0.1 t: consecutive chunks agree exactly.
    starts = np.arange(0, 20, 2)
    chunks = np.stack([(0.1 * (k + np.arange(N)))[:, None] * np.ones(14) for k in starts])
    b = BoundaryJumps()
    b.add_sequence(chunks, starts)
    s = b.summary()
    assert s["arm_jump_rad"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert s["arm_overlap_discrepancy_rad"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert s["arm_within_chunk_step_rad"]["mean"] == pytest.approx(0.1)


def test_boundary_jumps_reject_unordered_frames():
    with pytest.raises(ValueError, match="increase"):
        BoundaryJumps().add_sequence(_ramp_chunks(2, N), [3, 3])


def test_wilson_matches_published_values():
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score, no continuity correction).
    assert wilson_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=5e-5)
    assert wilson_interval(15, 148) == pytest.approx((0.0624, 0.1605), abs=5e-5)
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=5e-5)
    assert wilson_interval(1, 29) == pytest.approx((0.0061, 0.1718), abs=5e-5)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=5e-5)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=5e-5)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=5e-5)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 500), data=st.data())
def test_wilson_contains_the_estimate_and_stays_in_0_1(n, data):
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo2, hi2 = wilson_interval(k, n, z=1.0)  # a lower confidence gives a narrower interval
    assert lo2 >= lo - 1e-12 and hi2 <= hi + 1e-12


def test_latency_summary_by_hand():
    s = latency_summary([0.010, 0.020, 0.030, 0.040, 0.100], warmup=[1.5])
    assert s["count"] == 5
    assert s["p50_ms"] == pytest.approx(30.0)
    assert s["p90_ms"] == pytest.approx(40.0 + 0.6 * 60.0)  # linear interpolation between 40 and 100
    assert s["mean_ms"] == pytest.approx(40.0)
    assert s["max_ms"] == pytest.approx(100.0)
    assert s["warmup_ms"] == [pytest.approx(1500.0)]
    assert sum(s["histogram"]["counts"]) == 5
    assert latency_summary([])["p50_ms"] is None


def test_subtask_agreement_by_hand():
    annotated = np.array([0] * 10 + [1] * 10 + [2] * 10)
    monitor = np.array([0] * 13 + [1] * 17)  # 3 frames late into subtask 1, never reaches 2
    s = subtask_agreement(annotated, monitor, fps=10.0)
    assert s["frame_agreement"] == pytest.approx((10 + 7) / 30)
    assert s["boundaries"][0] == {"subtask": 1, "annotated_s": 1.0, "offset_s": pytest.approx(0.3)}
    assert s["boundaries"][1]["offset_s"] is None
    assert s["missed_boundaries"] == 1
    assert s["mean_abs_offset_s"] == pytest.approx(0.3)
    early = subtask_agreement(annotated, np.array([0] * 8 + [1] * 22), fps=10.0)
    assert early["boundaries"][0]["offset_s"] == pytest.approx(-0.2)
