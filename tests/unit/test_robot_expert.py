"""The scripted pick-and-place expert: kinematic checks and one closed-loop run in MuJoCo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from robot_description import MJCF_PATH

from atomvla_core.robot import JOINT_NAMES, arm_slice, gripper_index, home_position, load_joint_limits
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.sim.expert import PHASES, ExpertConfig, PickPlaceExpert, PlanningError

TABLE_TOP = 0.72
CUBE_HALF = 0.02


def _T(xyz, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = xyz
    return T


@pytest.fixture(scope="module")
def expert() -> PickPlaceExpert:
    return PickPlaceExpert(R1LiteKinematics())


CASES = [
    ("left", _T([0.50, 0.20, TABLE_TOP + CUBE_HALF], 0.4), _T([0.42, 0.05, TABLE_TOP + 0.005])),
    ("right", _T([0.45, -0.25, TABLE_TOP + CUBE_HALF], -1.0), _T([0.55, -0.05, TABLE_TOP + 0.005])),
]


@pytest.mark.parametrize("side,cube,bowl", CASES)
def test_plan_reaches_the_object_and_respects_limits(expert, side, cube, bowl) -> None:
    q0 = home_position()
    q0[gripper_index(side)] = 30.0  # start half closed: the approach must open it
    plan = expert.plan(q0, side, cube, bowl)
    kin, lim = expert.kin, load_joint_limits()
    T = plan.targets
    assert T.shape[1] == 14 and plan.dt == pytest.approx(1 / 15)
    assert np.all(T >= lim.lower - 1e-9) and np.all(T <= lim.upper + 1e-9)
    # speed: no joint moves faster than its limit between frames (first frame from q0 included)
    steps = np.abs(np.diff(np.vstack([q0, T]), axis=0))
    assert np.all(steps <= lim.max_velocity * plan.dt + 1e-9)
    # phases in order, contiguous, covering the plan
    assert [p.name for p in plan.phases] == list(PHASES)
    assert plan.phases[0].start_frame == 0 and plan.phases[-1].end_frame == len(T) - 1
    for a, b in zip(
        plan.phases, plan.phases[1:], strict=False
    ):  # strict=False: pairwise (the [1:] side is one shorter)
        assert b.start_frame == a.end_frame + 1
    # the grasp centre is on the object at the end of the descent, with the fingers across its faces
    g = plan.phase("descend").end_frame
    pose = kin.pose(f"{side}_grasp", T[g])
    assert np.linalg.norm(pose[:3, 3] - cube[:3, 3]) < 1e-3
    finger_axis = pose[:3, 1]
    assert max(abs(finger_axis @ cube[:3, 0]), abs(finger_axis @ cube[:3, 1])) > 0.999
    assert pose[2, 0] < -0.9  # approaching from above
    # gripper: open on arrival, closed from the close phase to the open phase, open at the end
    gi = gripper_index(side)
    assert T[plan.phase("approach").end_frame, gi] == 100.0 and T[g, gi] == 100.0
    closed = slice(plan.phase("close").end_frame, plan.phase("lower").end_frame + 1)
    assert np.all(T[closed, gi] == 0.0) and T[-1, gi] == 100.0
    # lifted: the grasp centre rose by the lift height; released above the bowl
    lifted = kin.pose(f"{side}_grasp", T[plan.phase("lift").end_frame])[:3, 3]
    assert lifted[2] - cube[2, 3] == pytest.approx(expert.cfg.lift_height, abs=1e-3)
    released = kin.pose(f"{side}_grasp", T[plan.phase("lower").end_frame])[:3, 3]
    np.testing.assert_allclose(released[:2], bowl[:2, 3], atol=1e-3)
    # the other arm holds still
    other = "right" if side == "left" else "left"
    assert np.all(T[:, arm_slice(other)] == q0[arm_slice(other)])
    # subtasks: pick = approach..lift, place = move..retreat
    pick, place = plan.subtasks
    assert pick.instruction == "Pick up the red cube" and place.instruction == "Place the red cube into the bowl"
    assert (pick.start_frame, pick.end_frame) == (0, plan.phase("lift").end_frame)
    assert (place.start_frame, place.end_frame) == (plan.phase("move").start_frame, len(T) - 1)
    assert plan.phase_at(g) == "descend" and plan.grasp_frame == g + 1


def test_plan_rejects_bad_input_and_unreachable_objects(expert) -> None:
    q0 = home_position()
    with pytest.raises(PlanningError, match="14-D"):
        expert.plan(q0[:12], "left", _T([0.5, 0.2, 0.74]), _T([0.4, 0, 0.72]))
    with pytest.raises(PlanningError, match="side"):
        expert.plan(q0, "both", _T([0.5, 0.2, 0.74]), _T([0.4, 0, 0.72]))  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="4x4"):
        expert.plan(q0, "left", np.eye(3), _T([0.4, 0, 0.72]))
    with pytest.raises(PlanningError, match="cannot grasp"):
        expert.plan(q0, "left", _T([1.5, 0.2, 0.74]), _T([0.4, 0, 0.72]))
    with pytest.raises(PlanningError, match="above the target"):
        expert.plan(q0, "left", _T([0.5, 0.2, 0.74]), _T([0.5, -1.2, 0.72]))


def test_rate_sets_the_frame_count(expert) -> None:
    side, cube, bowl = CASES[0]
    slow = PickPlaceExpert(expert.kin, ExpertConfig(rate_hz=30.0)).plan(home_position(), side, cube, bowl)
    fast = expert.plan(home_position(), side, cube, bowl)
    assert slow.dt == pytest.approx(1 / 30)
    assert abs(len(slow) * slow.dt - len(fast) * fast.dt) < 0.1 * len(fast) * fast.dt


def _world(cube: np.ndarray, bowl: np.ndarray) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec.from_file(str(MJCF_PATH))
    wb = spec.worldbody
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1])
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.65, 0, TABLE_TOP - 0.02], size=[0.3, 0.6, 0.02])
    body = wb.add_body(name="cube", pos=cube[:3, 3].tolist(), quat=[np.cos(0.2), 0, 0, np.sin(0.2)])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_HALF] * 3, mass=0.08)
    # a bowl stand-in: a tray 16 cm across, walls 4 cm high, bottom at the target origin
    tray = wb.add_body(name="tray", pos=bowl[:3, 3].tolist())
    tray.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0, 0, -0.0025], size=[0.08, 0.08, 0.0025])
    for x, y, sx, sy in (
        (0.08, 0, 0.003, 0.08),
        (-0.08, 0, 0.003, 0.08),
        (0, 0.08, 0.08, 0.003),
        (0, -0.08, 0.08, 0.003),
    ):
        tray.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[x, y, 0.02], size=[sx, sy, 0.02])
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return m, d


def test_expert_puts_the_cube_into_the_tray_in_mujoco(expert) -> None:
    side, bowl = "left", _T([0.42, 0.05, TABLE_TOP + 0.005])
    cube = _T([0.50, 0.20, TABLE_TOP + CUBE_HALF], 0.4)
    m, d = _world(cube, bowl)
    mujoco.mj_step(m, d, 100)  # let the cube settle
    plan = expert.plan(home_position(), side, cube, bowl)
    act = [m.actuator(n).id for n in JOINT_NAMES]
    per_frame = int(round(plan.dt / m.opt.timestep))
    lifted = False
    for i, q in enumerate(plan.targets):
        d.ctrl[act] = q
        mujoco.mj_step(m, d, per_frame)
        if i == plan.phase("lift").end_frame:
            lifted = d.body("cube").xpos[2] > TABLE_TOP + CUBE_HALF + 0.1
    mujoco.mj_step(m, d, 250)
    assert lifted, "the cube was not lifted by the end of the lift phase"
    final = d.body("cube").xpos
    assert np.linalg.norm(final[:2] - bowl[:2, 3]) < 0.06  # inside the tray's 16 cm square
    assert final[2] == pytest.approx(bowl[2, 3] + CUBE_HALF, abs=0.01)  # resting on its bottom


def test_plans_succeed_over_the_workspace_without_sagging(expert) -> None:
    """Random cube/bowl placements in the README workspace: every plan succeeds; joint-space moves
    (approach, move) keep the grasp centre within 3 cm of their lower end point's height."""
    rng = np.random.default_rng(4)
    for k in range(10):
        side = "left" if k % 2 == 0 else "right"
        sign = 1.0 if side == "left" else -1.0
        cube = _T(
            [rng.uniform(0.38, 0.58), sign * rng.uniform(0.0, 0.35), TABLE_TOP + CUBE_HALF], rng.uniform(-np.pi, np.pi)
        )
        bowl = _T([rng.uniform(0.38, 0.58), sign * rng.uniform(0.0, 0.35), TABLE_TOP + 0.005])
        plan = expert.plan(home_position(), side, cube, bowl)
        for name in ("approach", "move"):
            p = plan.phase(name)
            z = [
                expert.kin.pose(f"{side}_grasp", plan.targets[i])[2, 3]
                for i in range(max(p.start_frame - 1, 0), p.end_frame + 1)
            ]
            assert min(z[0], z[-1]) - min(z) < 0.03, (k, name)


def _heading(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


@pytest.mark.parametrize("side,xy", [("left", (0.52, 0.25)), ("right", (0.50, -0.22))])
def test_grasp_heading_follows_the_cube_yaw_continuously(expert, side, xy) -> None:
    # nominal_heading 0: of the cube's four symmetric grasps the one nearest heading 0 wins, so the
    # heading (and the wrist joint) tracks the cube's yaw without jumps inside +-45 deg.
    bowl = _T([0.45, 0.0, TABLE_TOP + 0.005])
    q0 = home_position()
    yaws = np.radians(np.linspace(-40, 40, 9))
    headings, wrists = [], []
    for yaw in yaws:
        for turn in (0.0, np.pi / 2, np.pi):  # the same cube turned by its symmetry: the same grasp
            plan = expert.plan(q0, side, _T([xy[0], xy[1], TABLE_TOP + CUBE_HALF], yaw + turn), bowl)
            h = _heading(plan.grasp_pose)
            assert abs((h - yaw + np.pi) % (2 * np.pi) - np.pi) < 1e-6
        headings.append(h)
        wrists.append(plan.targets[plan.grasp_frame, arm_slice(side)][5])
    assert np.all(np.abs(np.diff(wrists)) < 0.25)  # 10 deg yaw steps: the wrist roll moves ~0.17 rad
    # the old rule (nearest pre-grasp to the current pose) is still there when asked for
    old = PickPlaceExpert(expert.kin, ExpertConfig(nominal_heading=None))
    plan = old.plan(q0, side, _T([xy[0], xy[1], TABLE_TOP + CUBE_HALF], yaws[0]), bowl)
    assert plan.targets.shape[1] == 14
