"""The MJCF's actuators: joint targets converge without oscillation; a closed gripper holds a cube."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from robot_description import MJCF_PATH

from atomvla_core.robot import JOINT_NAMES, TORSO_DEFAULT, TORSO_JOINT_NAMES, home_position, load_joint_limits
from atomvla_core.robot.kinematics import R1LiteKinematics, grasp_pose

TABLE_TOP = 0.72
CUBE_HALF = 0.02


def _world(cube_xy: tuple[float, float] | None = None) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The robot plus a floor, a table (top at 0.72 m) and optionally a free 4 cm, 80 g cube."""
    spec = mujoco.MjSpec.from_file(str(MJCF_PATH))
    wb = spec.worldbody
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.65, 0, TABLE_TOP - 0.02], size=[0.28, 0.6, 0.02])
    if cube_xy is not None:
        cube = wb.add_body(name="cube", pos=[cube_xy[0], cube_xy[1], TABLE_TOP + CUBE_HALF])
        cube.add_freejoint()
        cube.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_HALF] * 3, mass=0.08, friction=[1.0, 0.005, 0.0001])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return m, d


def _command(m: mujoco.MjModel, d: mujoco.MjData, q14: np.ndarray, teleport: bool = False) -> None:
    for i, n in enumerate(JOINT_NAMES):
        d.ctrl[m.actuator(n).id] = q14[i]
        if teleport and "gripper" not in n:
            d.qpos[m.joint(n).qposadr[0]] = q14[i]
    if teleport:
        mujoco.mj_forward(m, d)


def _run(m: mujoco.MjModel, d: mujoco.MjData, seconds: float) -> None:
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)


def _arm_q(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    return np.array([d.qpos[m.joint(n).qposadr[0]] for n in JOINT_NAMES if "gripper" not in n])


def test_home_keyframe_is_at_rest() -> None:
    m, d = _world()
    q0 = _arm_q(m, d)
    _run(m, d, 1.0)
    np.testing.assert_allclose(_arm_q(m, d), q0, atol=1e-3)
    np.testing.assert_allclose([d.qpos[m.joint(n).qposadr[0]] for n in TORSO_JOINT_NAMES], TORSO_DEFAULT, atol=1e-3)


def test_joint_targets_converge_without_oscillation() -> None:
    m, d = _world()
    lim = load_joint_limits()
    rng = np.random.default_rng(0)
    start = home_position()
    target = lim.clip(start + rng.uniform(-0.3, 0.3, 14), margin=0.05)
    target[[6, 13]] = 100.0
    arm = [i for i, n in enumerate(JOINT_NAMES) if "gripper" not in n]
    step = target[arm] - start[arm]
    _command(m, d, target)
    overshoot, trace = 0.0, []
    for _ in range(int(1.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        q = _arm_q(m, d)
        trace.append(q)
        overshoot = max(overshoot, float(np.max((q - target[arm]) * np.sign(step))))
    q = _arm_q(m, d)
    np.testing.assert_allclose(q, target[arm], atol=2e-3)
    assert np.abs(d.qvel).max() < 1e-2
    assert overshoot < 0.03 * np.abs(step).max()  # at most 3 % overshoot of a 0.3 rad step
    # settles: within 5 % of each step after 0.5 s
    at_half = trace[int(0.5 / m.opt.timestep)]
    assert np.all(np.abs(at_half - target[arm]) <= 0.05 * np.abs(step) + 1e-3)


@pytest.mark.parametrize("speed_fraction", [0.5, 1.0])
def test_every_arm_joint_follows_a_ramp_at_its_velocity_limit(speed_fraction) -> None:
    # Before the damping moved into the servo (kv), joint 1 (27 N m against 50 N m s/rad of
    # passive damping) saturated at 0.54 rad/s and lagged a 0.75 rad/s ramp by up to 0.23 rad.
    m, d = _world()
    limits = load_joint_limits()
    q0 = _arm_q(m, d)
    arm_names = [n for n in JOINT_NAMES if "gripper" not in n]
    v = np.array([speed_fraction * limits.max_velocity[JOINT_NAMES.index(n)] for n in arm_names])
    duration = 0.4  # inside the position limits from home for every joint
    target = np.array(q0)
    lags, speeds = [], []
    sign = np.where(q0 > 0, -1.0, 1.0)  # ramp away from the nearer position limit
    for k in range(1, int(round(duration / m.opt.timestep)) + 1):
        target = q0 + sign * v * min(k * m.opt.timestep, duration)
        q14 = np.zeros(len(JOINT_NAMES))
        q14[[JOINT_NAMES.index(n) for n in arm_names]] = target
        for i, n in enumerate(JOINT_NAMES):
            if "gripper" in n:
                q14[i] = 100.0
        _command(m, d, q14)
        mujoco.mj_step(m, d)
        lags.append(np.abs(target - _arm_q(m, d)))
        speeds.append(np.abs([d.qvel[m.joint(n).dofadr[0]] for n in arm_names]))
    lags, speeds = np.array(lags), np.array(speeds)
    assert np.all(speeds[-1] >= 0.95 * v), (speeds[-1], v)  # every joint reached the ramp's speed
    # lag ~ kv * v / kp after the start transient: well inside the streamer's 0.25 rad guard
    assert lags.max() < 0.06, lags.max(axis=0)


def _pick(m: mujoco.MjModel, d: mujoco.MjData, side: str, xy: tuple[float, float], close: bool) -> None:
    """Scripted top-down pick with Cartesian waypoints through the IK; lifts 12 cm."""
    kin = R1LiteKinematics()
    centre = np.array([xy[0], xy[1], TABLE_TOP + CUBE_HALF])
    gi = JOINT_NAMES.index(f"{side}_gripper")
    q = home_position()
    path = []
    for h in np.linspace(0.12, 0.0, 13):
        r = kin.ik(side, grasp_pose(centre + [0, 0, h]), q)
        assert r.success
        q = r.q
        path.append(q.copy())
    _command(m, d, path[0], teleport=True)
    _run(m, d, 0.4)
    for q in path[1:]:
        _command(m, d, q)
        _run(m, d, 0.08)
    _run(m, d, 0.3)
    grasp = d.site_xpos[m.site(f"{side}_grasp_site").id]
    assert np.linalg.norm(grasp - centre) < 3e-3  # the tracker puts the grasp centre on the cube
    for i, q in enumerate(path[::-1]):  # close at the bottom (0.6 s), then lift
        q = q.copy()
        q[gi] = 0.0 if close else 100.0
        _command(m, d, q)
        _run(m, d, 0.6 if i == 0 else 0.08)
    _run(m, d, 1.0)


@pytest.mark.parametrize("side,xy", [("left", (0.5, 0.2)), ("right", (0.45, -0.25))])
def test_closed_gripper_lifts_and_holds_a_4cm_cube(side, xy) -> None:
    m, d = _world(xy)
    _pick(m, d, side, xy, close=True)
    cube = d.body("cube").xpos
    assert cube[2] > TABLE_TOP + CUBE_HALF + 0.10  # lifted ~12 cm and held for 1 s
    grasp = d.site_xpos[m.site(f"{side}_grasp_site").id]
    assert np.linalg.norm(cube - grasp) < 0.01  # still between the pads
    f1 = d.qpos[m.joint(f"{side}_gripper_finger_joint1").qposadr[0]]
    f2 = d.qpos[m.joint(f"{side}_gripper_finger_joint2").qposadr[0]]
    assert f1 == pytest.approx(CUBE_HALF, abs=2e-3) and f2 == pytest.approx(-f1, abs=2e-3)  # pads on the faces


def test_open_gripper_leaves_the_cube_on_the_table() -> None:
    m, d = _world((0.5, 0.2))
    _pick(m, d, "left", (0.5, 0.2), close=False)
    assert d.body("cube").xpos[2] == pytest.approx(TABLE_TOP + CUBE_HALF, abs=3e-3)
