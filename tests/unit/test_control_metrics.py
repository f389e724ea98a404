"""Finite-difference metrics, cycle timing and the watchdog clock logic."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.control import (
    ChunkWatchdog,
    CycleTiming,
    KinematicLimits,
    count_violations,
    finite_differences,
    limit_ratios,
)


def test_finite_differences_of_a_cubic():
    dt = 0.01
    t = np.arange(50) * dt
    q = (2.0 * t**3)[:, None]
    v, a, j = finite_differences(q, dt)
    np.testing.assert_allclose(j, 12.0, rtol=1e-6)  # third difference of 2 t^3 is exactly 12 dt^3
    assert v.shape == (49, 1) and a.shape == (48, 1) and j.shape == (47, 1)


def test_violations_and_ratios_see_a_step():
    lim = KinematicLimits(np.array([1.0]), np.array([10.0]), np.array([100.0]))
    q = np.r_[np.zeros(10), np.ones(10)][:, None]  # a step: infinite everything
    assert count_violations(q, 0.01, lim, np.array([-5.0]), np.array([5.0])) > 0
    assert limit_ratios(q, 0.01, lim)["velocity"] == pytest.approx(100.0)
    smooth = np.linspace(0, 0.05, 20)[:, None]  # 0.26 rad/s, constant
    assert count_violations(smooth, 0.01, lim, np.array([-5.0]), np.array([5.0])) == 0
    assert count_violations(smooth, 0.01, lim, np.array([-5.0]), np.array([0.01])) > 0


def test_cycle_timing_summary():
    t = CycleTiming(window=100)
    assert np.isnan(t.summary()["period_mean_ms"])
    for k in range(200):
        t.record(k * 0.01 + (0.005 if k == 150 else 0.0), 50e-6)
    s = t.summary()
    assert s["period_mean_ms"] == pytest.approx(10.0, abs=0.1)
    assert s["period_max_ms"] == pytest.approx(15.0)
    assert s["compute_p99_us"] == pytest.approx(50.0)
    assert t.cycles == 200


def test_watchdog():
    w = ChunkWatchdog(0.2)
    assert not w.expired(100.0)  # nothing to watch before the first chunk
    w.feed(1.0)
    assert not w.expired(1.2) and w.expired(1.2001)
    w.clear()
    assert not w.expired(5.0)
    with pytest.raises(ValueError):
        ChunkWatchdog(0.0)
