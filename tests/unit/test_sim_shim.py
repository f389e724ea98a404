"""Shim logic without ROS: vendor command checks, warning throttle, pacing and schedules
(synthetic clocks throughout)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.robot import arm_slice, load_joint_limits
from atomvla_core.sim.shim import (
    NOT_FINITE,
    OUT_OF_RANGE,
    WRONG_LENGTH,
    CommandRejected,
    Periodic,
    PhysicsPacer,
    SimClock,
    RateMeter,
    WarnThrottle,
    check_arm_command,
    check_gripper_command,
)

LIMITS = load_joint_limits()


def _reason(fn, *args) -> str:
    with pytest.raises(CommandRejected) as e:
        fn(*args)
    return e.value.reason


@settings(max_examples=60, deadline=None)
@given(side=st.sampled_from(["left", "right"]), u=st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6))
def test_any_in_range_arm_command_is_accepted_unchanged(side, u):
    lo, hi = LIMITS.lower[arm_slice(side)], LIMITS.upper[arm_slice(side)]
    q = np.clip(lo + np.asarray(u) * (hi - lo), lo, hi)
    assert np.array_equal(check_arm_command(side, list(q), LIMITS), q)
    # within the 1e-6 rad tolerance outside a limit: accepted, clipped onto the limit
    assert np.array_equal(check_arm_command(side, list(np.minimum(q, hi) + 5e-7 * (q == hi)), LIMITS), q)


@settings(max_examples=60, deadline=None)
@given(side=st.sampled_from(["left", "right"]), j=st.integers(0, 5), excess=st.floats(1e-4, 10.0), above=st.booleans())
def test_any_out_of_range_joint_is_rejected(side, j, excess, above):
    lo, hi = LIMITS.lower[arm_slice(side)], LIMITS.upper[arm_slice(side)]
    q = (lo + hi) / 2
    q[j] = hi[j] + excess if above else lo[j] - excess
    with pytest.raises(CommandRejected, match=f"{side}_arm_joint{j + 1}") as e:
        check_arm_command(side, q, LIMITS)
    assert e.value.reason == OUT_OF_RANGE


def test_malformed_arm_commands():
    mid = list((LIMITS.lower[:6] + LIMITS.upper[:6]) / 2)
    assert _reason(check_arm_command, "left", mid[:5], LIMITS) == WRONG_LENGTH
    assert _reason(check_arm_command, "left", mid + [0.0], LIMITS) == WRONG_LENGTH
    assert _reason(check_arm_command, "left", [], LIMITS) == WRONG_LENGTH
    for bad in (math.nan, math.inf, -math.inf):
        assert _reason(check_arm_command, "right", mid[:5] + [bad], LIMITS) == NOT_FINITE


def test_gripper_commands():
    assert check_gripper_command("left", [0.0]) == 0.0 and check_gripper_command("right", [100.0]) == 100.0
    assert check_gripper_command("left", [42.5]) == 42.5
    assert _reason(check_gripper_command, "left", []) == WRONG_LENGTH
    assert _reason(check_gripper_command, "left", [10.0, 20.0]) == WRONG_LENGTH
    assert _reason(check_gripper_command, "left", [math.nan]) == NOT_FINITE
    assert _reason(check_gripper_command, "left", [100.5]) == OUT_OF_RANGE
    assert _reason(check_gripper_command, "left", [-1.0]) == OUT_OF_RANGE


def test_warn_throttle_is_per_key():
    th = WarnThrottle(period_s=1.0)
    assert th.should_warn("a", 0.0)
    assert not th.should_warn("a", 0.5)
    assert th.should_warn("b", 0.5)  # another topic/reason is not hidden by the first
    assert not th.should_warn("a", 0.99)
    assert th.should_warn("a", 1.0)
    assert th.suppressed["a"] == 2 and th.suppressed["b"] == 0


@pytest.mark.parametrize("rtf", [0.5, 1.0, 2.0])
def test_pacer_keeps_sim_time_at_rtf_times_wall_time(rtf):
    dt = 0.002
    pacer = PhysicsPacer(dt, real_time_factor=rtf)
    steps, wall = 0, 100.0
    pacer.start(wall, steps)
    rng = np.random.default_rng(0)
    for _ in range(2000):  # irregular wake-ups, like a real sleep
        wall += rng.uniform(0.0005, 0.004)
        steps += pacer.steps_due(wall, steps)
        assert abs(steps * dt - rtf * (wall - 100.0)) <= dt + 1e-9
    assert pacer.overruns == 0
    assert pacer.wall_time_of_step(steps + 1) > wall - 1e-9


def test_pacer_drops_a_backlog_instead_of_bursting():
    pacer = PhysicsPacer(0.002, real_time_factor=1.0, max_lag_s=0.05)
    pacer.start(0.0, 0)
    assert pacer.steps_due(0.01, 0) == 5
    assert pacer.steps_due(1.01, 5) == 25  # stalled for a second: run at most 50 ms worth
    assert pacer.overruns == 1 and pacer.dropped_steps == 500 - 25
    assert pacer.steps_due(1.02, 30) == 5  # then back to real time from the new anchor
    with pytest.raises(ValueError, match="real_time_factor"):
        PhysicsPacer(0.002, real_time_factor=0.0)


def test_sim_clock_ticks_on_physics_steps_and_stays_monotonic_across_episodes():
    clock = SimClock(0.002, epoch=1000.0, rate_hz=100.0)
    ticks = [clock.now for _ in range(1000) if clock.advance()]
    assert len(ticks) == 200 and clock.publish_every == 5
    assert np.allclose(np.diff(ticks), 0.01) and ticks[0] == pytest.approx(1000.01)
    # the shim never rewinds it on /sim/reset: time only goes forward for the nodes' timers
    assert clock.now == pytest.approx(1002.0)
    with pytest.raises(ValueError, match="divide the physics rate"):
        SimClock(0.002, epoch=0.0, rate_hz=300.0)
    with pytest.raises(ValueError, match="> 0"):
        SimClock(0.002, epoch=0.0, rate_hz=0.0)


def test_periodic_fires_once_per_period_and_skips_missed_ticks():
    p = Periodic(rate_hz=10.0)
    fired = [t for t in np.arange(0.0, 1.0, 0.002) if p.due(float(t))]
    assert len(fired) == 10
    assert np.allclose(np.diff(fired), 0.1, atol=0.0021)
    assert p.due(5.0) and not p.due(5.05) and p.due(5.1)  # late: one tick, no burst of 40
    off = Periodic(rate_hz=0.0)
    assert not off.due(0.0) and not off.due(1e6)


def test_rate_meter():
    m = RateMeter(window_s=2.0)
    for i in range(1000):
        m.tick(i * 0.004)  # 250 Hz
    assert m.rate(4.0) == pytest.approx(250.0, rel=0.01)
    assert m.rate(10.0) == 0.0  # stale: nothing in the window
