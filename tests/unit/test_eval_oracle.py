"""The oracle policy (`eval sim --policy oracle`): the expert's plan served as chunks through the
eval's scheduler, ChunkStreamer and success check."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.eval.oracle import OraclePolicy
from atomvla_core.sim.tasks import pose_matrix
from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim


class _Plan:
    dt = 0.1
    targets = np.arange(5, dtype=float)[:, None] * np.ones((1, 14))


def test_chunk_samples_the_plan_at_the_chunk_times_and_holds_its_end():
    pol = OraclePolicy(chunk_size=4, policy_rate_hz=20.0)
    pol.plan = _Plan()
    pol._t0, pol._now = 1.0, 1.25  # 0.25 s into the plan = frame 2.5
    chunk = pol.predict_chunk({}, np.zeros(14), "x")
    assert chunk.shape == (4, 14)
    np.testing.assert_allclose(chunk[:, 0], [2.5, 3.0, 3.5, 4.0])
    pol._now = 9.0  # far past the end: the last target
    np.testing.assert_allclose(pol.predict_chunk({}, np.zeros(14), "x")[:, 3], 4.0)


def test_without_a_plan_it_holds_the_measured_pose():
    q = np.linspace(-1, 1, 14)
    np.testing.assert_array_equal(OraclePolicy(chunk_size=3).predict_chunk({}, q, "x"), np.tile(q, (3, 1)))


def test_pose_matrix_turns_a_yaw_quaternion_into_a_rotation():
    yaw = 0.3
    T = pose_matrix(np.array([0.1, 0.2, 0.3, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]))
    assert np.arctan2(T[1, 0], T[0, 0]) == pytest.approx(yaw)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])


def test_oracle_succeeds_on_held_out_seeds_with_inference_delay():
    cfg = SimEvalConfig(seed=1000, episodes=3, inference_delay_s=0.05, max_duration_s=20.0)
    res = evaluate_in_sim(OraclePolicy(chunk_size=10, policy_rate_hz=cfg.policy_rate_hz), cfg)
    for e in res.episodes:
        assert e.success, (e.seed, e.end_reason, e.notes)
        assert e.time_to_success_s > 3.0  # placed by the plan, not true at reset
        assert e.rejections == {} and e.final_image is None  # nothing rendered for a ground-truth policy
    assert [e.seed for e in res.episodes] == [1000, 1001, 1002]
