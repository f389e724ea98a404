"""Dwelled success: the cube must rest in the bowl, released, for 0.5 s of sim time.

Physics cases run real MuJoCo states through SimRobot; the monitor's timing logic is checked on
synthetic streams against a brute-force definition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.robot import gripper_index
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.sim import RenderConfig, SimConfig, SimRobot, SuccessConfig, SuccessMonitor

NO_CAMERAS = SimConfig(render=RenderConfig(cameras={}))
DWELL = 0.5  # the requirement (issue 12), not read back from the config under test


def _run(sim: SimRobot, seconds: float) -> tuple[list[float], list[bool], list[bool]]:
    """Physics steps holding the targets; per step (time, in_target now, dwelled success)."""
    t, inside, ok = [], [], []
    for _ in range(int(round(seconds / sim.config.timestep))):
        sim.advance(1)
        t.append(sim.time)
        inside.append(sim.in_target())
        ok.append(sim.is_success())
    return t, inside, ok


def _bowl_rest(sim: SimRobot) -> np.ndarray:
    """Cube centre resting on the bowl's inner bottom (1 mm above it)."""
    bowl = sim.object_poses()["bowl"][:3]
    return bowl + [0.0, 0.0, 0.02 + 0.001]


def test_cube_at_rest_in_the_bowl_succeeds_only_after_the_dwell():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("cube_to_bowl", seed=4, render=False)
    sim.advance(50)
    sim.set_object_pose("red_cube", _bowl_rest(sim))
    t0 = sim.time
    assert sim.in_target() and not sim.is_success()
    t, inside, ok = _run(sim, 1.0)
    assert all(inside)  # the predicate held throughout: only the dwell separates it from success
    first = t[ok.index(True)]
    assert DWELL - 1e-6 <= first - t0 <= DWELL + 0.1, first - t0  # + the 1 mm drop settling, 100 Hz samples
    assert all(ok[ok.index(True) :])  # and it stays while the cube rests
    assert sim.observe(render=False).success and sim.success_monitor.first_success_time == pytest.approx(first)


def test_cube_thrown_out_through_the_bowl_never_succeeds():
    """Inside the bowl, but leaving it at 2 m/s: in the region for some steps, never a success."""
    sim = SimRobot(NO_CAMERAS)
    sim.reset("cube_to_bowl", seed=4, render=False)
    bowl = sim.object_poses()["bowl"][:3]
    sim.set_object_pose("red_cube", bowl + [0.0, 0.0, 0.03])
    v = sim.index.object_dof["red_cube"]
    away = -np.sign(bowl[1]) if bowl[1] != 0 else 1.0  # towards the robot's centre line, over the table
    sim.data.qvel[v : v + 3] = [0.0, 0.8 * away, 2.0]
    t, inside, ok = _run(sim, 2.0)
    assert sum(inside) >= 3, "the cube should have been inside the bowl for a few steps on its way out"
    assert not any(ok) and not sim.success_monitor.achieved
    assert not inside[-1], "the cube should have landed outside the bowl"


def test_cube_dropped_into_the_bowl_counts_only_once_it_rests():
    """Falling in from 15 cm it is inside (by the predicate) while still bouncing: not a success yet."""
    sim = SimRobot(NO_CAMERAS)
    sim.reset("cube_to_bowl", seed=2, render=False)
    sim.set_object_pose("red_cube", _bowl_rest(sim) + [0.0, 0.0, 0.15])
    v = sim.index.object_dof["red_cube"]
    t, inside, ok, speed = [], [], [], []
    for _ in range(1000):  # 2 s
        sim.advance(1)
        t.append(sim.time)
        inside.append(sim.in_target())
        ok.append(sim.is_success())
        speed.append(float(np.linalg.norm(sim.data.qvel[v : v + 3])))
    k_in = inside.index(True)
    assert speed[k_in] > 1.0, "it should enter the bowl falling fast"
    assert ok[-1], "it should end up at rest in the bowl"
    k_ok = ok.index(True)
    # at rest (< 5 cm/s) and inside for the whole dwell before the first success
    k_rest = max(k for k in range(k_ok) if not (inside[k] and speed[k] < 0.05)) + 1
    assert t[k_ok] - t[k_rest] >= DWELL - 1e-6 and t[k_ok] - t[k_in] >= DWELL


def _down(yaw: float) -> np.ndarray:
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def test_cube_held_in_the_bowl_by_the_gripper_never_succeeds_until_released():
    sim = SimRobot(NO_CAMERAS)
    obs = sim.reset("cube_to_bowl", seed=4, render=False)
    side, gi, kin = sim.layout.arm, gripper_index(sim.layout.arm), R1LiteKinematics()
    sim.set_object_pose("red_cube", _bowl_rest(sim), quat=sim.object_poses()["bowl"][3:])
    _run(sim, 0.3)
    cube = sim.object_poses()["red_cube"]
    yaw = (_yaw(cube[3:]) + np.pi / 4) % (np.pi / 2) - np.pi / 4
    q = obs.joint_position.copy()

    def go(pos, g, steps=60, hold=25):
        nonlocal q
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _down(yaw), pos
        r = kin.ik(side, T, q)
        assert r.success, f"IK failed for {pos}"
        q1 = r.q.copy()
        q1[gi] = g
        t, ok = [], []
        for i in range(1, steps + 1):
            obs = sim.step(q + (q1 - q) * i / steps, render=False)
            t.append(obs.time)
            ok.append(obs.success)
        q = q1
        th, _, okh = _run(sim, hold * 0.02)
        return t + th, ok + okh

    go(cube[:3] + [0, 0, 0.12], 100)
    _, ok = go(cube[:3], 100)
    assert ok[-1], "resting in the bowl, the open hand around it: a success before the grasp"
    _, ok = go(cube[:3], 0, steps=30, hold=100)  # closed on the cube inside the bowl, 2 s
    assert sim.index.robot_touches(sim.data, sim.index.body["red_cube"])
    g_held = float(sim.joint_position()[gi])
    assert g_held < 45, "the gripper should be stopped by the cube"
    assert not any(ok[30:]), "held in the bowl (2 s after the close command) must not count"
    assert sim.in_target() is False  # the predicate too (contact)
    # a closed gripper alone also blocks it (no contact reported)
    m = SuccessMonitor()
    assert not any(m.update(0.01 * k, True, 0.0, g_held, False) for k in range(200))
    # released at rest in the bowl: success, but only a dwell after the opening began
    t_open = sim.time
    t, ok = go(cube[:3], 100, steps=20, hold=75)
    assert ok[-1], "released at rest in the bowl should succeed"
    assert t[ok.index(True)] >= t_open + DWELL


# --- the monitor's timing on synthetic streams ---------------------------------------------------

sample = st.tuples(
    st.floats(0.001, 0.2),  # dt to the next sample
    st.booleans(),  # inside
    st.sampled_from([0.0, 0.01, 0.049, 0.051, 0.5, float("nan")]),  # speed m/s
    st.sampled_from([0.0, 39.4, 49.9, 50.0, 100.0, float("nan")]),  # gripper
    st.booleans(),  # touching
)


@settings(max_examples=300, deadline=None)
@given(st.lists(sample, min_size=1, max_size=60), st.sampled_from([0.0, 0.1, 0.5]))
def test_success_iff_every_condition_held_for_a_dwell_window(stream, dwell):
    cfg = SuccessConfig(dwell_s=dwell)
    m = SuccessMonitor(cfg)
    t, times, conds = 0.0, [], []
    for i, (dt, inside, speed, g, touching) in enumerate(stream):
        t += dt
        got = m.update(t, inside, speed, g, touching)
        times.append(t)
        conds.append(inside and not touching and speed < cfg.rest_speed and g >= cfg.gripper_open_min)
        # brute force: some j <= i with the condition at every sample j..i spanning >= dwell
        want = any(all(conds[j : i + 1]) and times[i] - times[j] >= dwell - 1e-9 for j in range(i + 1))
        assert got == want == m.success, (i, conds, times)
        assert m.achieved == (m.first_success_time is not None)
    # latched: achieved iff success at some sample; first_success_time is the first such sample
    ever = [
        j
        for j in range(len(times))
        if any(all(conds[k : j + 1]) and times[j] - times[k] >= dwell - 1e-9 for k in range(j + 1))
    ]
    assert m.achieved == bool(ever)
    if ever:
        assert m.first_success_time == times[ever[0]]
    m.reset()
    assert not m.success and not m.achieved and m.first_success_time is None


def test_monitor_rejects_bad_config_and_time_going_back():
    assert SuccessConfig().dwell_s == DWELL and SimConfig().success == SuccessConfig()
    with pytest.raises(ValueError, match="dwell_s"):
        SuccessConfig(dwell_s=-1)
    with pytest.raises(ValueError, match="rest_speed"):
        SuccessConfig(rest_speed=0)
    with pytest.raises(ValueError, match="gripper_open_min"):
        SuccessConfig(gripper_open_min=120)
    m = SuccessMonitor()
    m.update(1.0, True, 0.0, 100.0, False)
    with pytest.raises(ValueError, match="time went back"):
        m.update(0.5, True, 0.0, 100.0, False)
