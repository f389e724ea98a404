"""Waypoint motion used by `make demo`: respects the joint limits, ends on every waypoint, and
the demo poses are reachable in the sim without touching the table."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.robot import home_position, load_joint_limits
from atomvla_core.sim import RenderConfig, SimConfig, SimRobot
from atomvla_core.sim.waypoints import Waypoint, WaypointTrajectory, demo_waypoints

LIMITS = load_joint_limits()


@settings(max_examples=15, deadline=None)
@given(
    u=st.lists(st.lists(st.floats(0.0, 1.0), min_size=14, max_size=14), min_size=1, max_size=4),
    frac=st.floats(0.2, 1.0),
)
def test_random_waypoints_stay_within_position_and_velocity_limits(u, frac):
    lo, hi = LIMITS.lower, LIMITS.upper
    wps = [
        Waypoint(f"w{i}", tuple(np.clip(lo + np.asarray(x) * (hi - lo), lo, hi)), hold_s=0.1) for i, x in enumerate(u)
    ]
    tr = WaypointTrajectory(home_position(), wps, LIMITS, speed_fraction=frac)
    dt = 4e-3
    ts = np.arange(0.0, tr.duration + 0.05, dt)
    q = np.stack([tr.target(t) for t in ts])
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
    v = np.abs(np.diff(q, axis=0)) / dt
    assert np.all(v <= LIMITS.max_velocity * frac * 1.01 + 1e-9)
    assert np.allclose(q[0], home_position())
    for i, t_check in tr.check_times():
        assert np.allclose(tr.target(t_check - 1e-6), wps[i].q, atol=1e-9)


def test_waypoint_outside_limits_is_refused():
    bad = np.array(home_position())
    bad[3] = 5.0
    with pytest.raises(ValueError, match="outside the joint limits.*left_arm_joint4"):
        WaypointTrajectory(home_position(), [Waypoint("bad", tuple(bad))], LIMITS)


def test_demo_waypoints_are_reached_in_sim_without_touching_the_world():
    sim = SimRobot(SimConfig(render=RenderConfig(cameras={})))
    obs = sim.reset("cube_to_bowl", seed=1, perturbation="all", render=False)
    tr = WaypointTrajectory(obs.joint_position, demo_waypoints(), LIMITS)
    checks = dict(tr.check_times())
    reached, world_contacts = {}, 0
    while sim.time < tr.duration:
        obs = sim.step(tr.target(sim.time), render=False)
        g = sim.data.contact.geom[: sim.data.ncon]
        r = sim.index.geom_is_robot[g]
        world_contacts += int((r[:, 0] ^ r[:, 1]).sum())
        for i, t in list(checks.items()):
            if obs.time >= t - 1e-9:
                reached[i] = np.abs(obs.joint_position - np.asarray(tr.waypoints[i].q))
                del checks[i]
    assert not checks and len(reached) == len(demo_waypoints())
    for i, err in reached.items():
        assert err[[0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]].max() < 0.01, tr.waypoints[i].name
        assert err[[6, 13]].max() < 2.0, tr.waypoints[i].name
    assert world_contacts == 0, "demo motion touched the table or an object"
