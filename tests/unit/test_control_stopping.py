"""The closed-form jerk-limited stop agrees with what Ruckig's velocity interface executes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ruckig import ControlInterface, InputParameter, Ruckig, Synchronization, Trajectory

from atomvla_core.control import stop_span, stopping_velocity
from atomvla_core.control.follower import reachable_speed
from atomvla_core.control.stopping import stop_offsets, stop_step


def ruckig_stop_extent(v: float, a: float, A: float, J: float) -> tuple[float, float]:
    otg, inp, traj = Ruckig(1, 0.01), InputParameter(1), Trajectory(1)
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.No
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [10.0], [A], [J]
    otg.calculate(inp, traj)
    ts = np.linspace(0.0, traj.duration, 3001)
    ps = np.array([traj.at_time(t)[0][0] for t in ts])
    return float(ps.min()), float(ps.max())


@settings(max_examples=150, deadline=None)
@given(
    v=st.floats(-2.5, 2.5),
    a_frac=st.floats(-1.0, 1.0),
    A=st.sampled_from([5.0, 8.0, 1500.0]),
    J=st.sampled_from([50.0, 80.0, 30000.0]),
    zero_a=st.booleans(),
)
def test_closed_form_stop_span_matches_ruckig(v, a_frac, A, J, zero_a):
    a = 0.0 if zero_a else a_frac * A
    lo, hi = stop_offsets(v, a, A, J)
    rlo, rhi = ruckig_stop_extent(v, a, A, J)
    scale = max(1e-3, abs(rlo), abs(rhi))
    assert abs(lo - rlo) <= 1e-6 * scale + 1e-9 and abs(hi - rhi) <= 1e-6 * scale + 1e-9


def test_stop_from_stopping_velocity_covers_exactly_the_distance():
    d = np.array([0.0, 1e-4, 0.01, 0.05, 0.3, 2.0])
    A, J = np.full(6, 5.0), np.full(6, 50.0)
    v = stopping_velocity(d, A, J)
    lo, hi = stop_span(np.zeros(6), v, np.zeros(6), A, J)
    np.testing.assert_allclose(hi, d, atol=1e-12)
    np.testing.assert_array_equal(lo, np.zeros(6))
    assert np.all(np.diff(v) > 0)


def test_stop_span_is_mirror_symmetric():
    lo, hi = stop_offsets(0.7, -2.0, 5.0, 50.0)
    mlo, mhi = stop_offsets(-0.7, 2.0, 5.0, 50.0)
    assert (lo, hi) == (-mhi, -mlo)


def _speed_up_distance(u, v, A, J):
    dv = v - u
    return np.where(dv < A * A / J, (u + v) * np.sqrt(dv / J), (v * v - u * u) / (2 * A) + (u + v) * A / (2 * J))


@settings(max_examples=100, deadline=None)
@given(u=st.floats(0.0, 2.0), d=st.floats(0.0, 1.0), small=st.booleans(), wrist=st.booleans())
def test_reachable_speed_inverts_the_speed_up_distance(u, d, small, wrist):
    A, J = (8.0, 80.0) if wrist else (5.0, 50.0)
    d = d * 1e-3 if small else d
    v = reachable_speed(np.array([d]), np.array([u]), np.array([A]), np.array([J]))[0]
    assert v >= u
    assert _speed_up_distance(u, v, A, J) == pytest.approx(d, rel=1e-6, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(v=st.floats(-2.5, 2.5), a_frac=st.floats(-1.0, 1.0), dt=st.sampled_from([0.01, 0.05, 0.3]))
def test_closed_form_stop_step_matches_ruckig(v, a_frac, dt):
    A, J = 8.0, 80.0
    a = a_frac * A
    otg, inp, traj = Ruckig(1, 0.01), InputParameter(1), Trajectory(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [10.0], [A], [J]
    otg.calculate(inp, traj)
    p_r, v_r, a_r = (x[0] for x in traj.at_time(dt))
    x, v2, a2 = stop_step(v, a, A, J, dt)
    assert (
        x == pytest.approx(p_r, abs=1e-9) and v2 == pytest.approx(v_r, abs=1e-9) and a2 == pytest.approx(a_r, abs=1e-8)
    )
