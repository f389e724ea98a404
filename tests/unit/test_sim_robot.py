"""SimRobot: seeded resets are bit-reproducible, the success check follows the cube, targets drive
the joints, perturbations show up in the physics scene."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.robot import JOINT_NAMES, arm_slice, gripper_index, home_position
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.sim import CameraConfig, RenderConfig, SimConfig, SimRobot

NO_CAMERAS = SimConfig(render=RenderConfig(cameras={}))


@pytest.fixture(scope="module")
def kin() -> R1LiteKinematics:
    return R1LiteKinematics()


def _down(yaw: float) -> np.ndarray:
    """Gripper pointing down (approach x = -z), fingers closing along (-sin yaw, cos yaw, 0)."""
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return np.stack([x, y, np.cross(x, y)], axis=1)


def _yaw(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


class Scripted:
    """Moves the task arm through Cartesian waypoints with IK (a test helper, not the expert)."""

    def __init__(self, sim: SimRobot, kin: R1LiteKinematics, q: np.ndarray) -> None:
        self.sim, self.kin, self.q, self.side = sim, kin, q.copy(), sim.layout.arm

    def go(self, pos: np.ndarray, gripper: float, yaw: float, steps: int = 60, hold: int = 25):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = _down(yaw), pos
        r = self.kin.ik(self.side, T, self.q)
        assert r.success, f"IK failed for {pos}: {r.pos_err:.4f} m"
        q1 = r.q.copy()
        q1[gripper_index(self.side)] = gripper
        q0 = self.q
        for i in range(1, steps + 1):
            obs = self.sim.step(q0 + (q1 - q0) * i / steps, render=False)
        for _ in range(hold):
            obs = self.sim.step(q1, render=False)
        self.q = q1
        return obs


def test_seeded_reset_is_bit_reproducible():
    a, b = SimRobot(NO_CAMERAS), SimRobot(NO_CAMERAS)
    target = home_position()
    target[arm_slice("left")] += 0.2
    runs = []
    for sim in (a, b, a):  # a twice: a reset must not depend on what ran before
        obs0 = sim.reset("cube_to_bowl", seed=7, perturbation="distractor", render=False)
        for _ in range(20):
            obs = sim.step(target, render=False)
        runs.append((obs0, obs, sim.qpos(), sim.data.qvel.copy()))
    for other in runs[1:]:
        for x, y in zip(runs[0], other, strict=True):
            if isinstance(x, np.ndarray):
                assert np.array_equal(x, y)
            else:
                assert np.array_equal(x.joint_position, y.joint_position) and x.time == y.time
                for k in x.object_poses:
                    assert np.array_equal(x.object_poses[k], y.object_poses[k])
    c = SimRobot(NO_CAMERAS).reset("cube_to_bowl", seed=8, render=False)
    assert not np.array_equal(c.object_poses["red_cube"], runs[0][0].object_poses["red_cube"])


def test_reset_observation_contents():
    sim = SimRobot(NO_CAMERAS)
    obs = sim.reset("cube_to_bowl", seed=1, render=False)
    assert obs.time == 0.0 and obs.task == "cube_to_bowl" and obs.instruction == "put the red cube into the bowl"
    assert obs.joint_position.shape == (len(JOINT_NAMES),) == obs.joint_velocity.shape
    assert np.allclose(obs.joint_position, home_position(), atol=2e-3)  # settled at home, grippers open
    assert obs.joint_position[gripper_index("left")] == pytest.approx(100.0, abs=0.5)
    assert set(obs.object_poses) == {"red_cube", "bowl"} and obs.images == {}
    assert not obs.success
    # objects rest on the table after the settle steps
    top = sim.layout.workspace.table.height
    assert obs.object_poses["red_cube"][2] == pytest.approx(top + 0.02, abs=2e-3)
    assert np.linalg.norm(sim.data.qvel[sim.index.object_dof["red_cube"] :][:6]) < 0.05


def test_targets_drive_joints_and_bad_targets_raise():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("cube_to_bowl", seed=0, render=False)
    target = home_position()
    target[arm_slice("right")] = [0.3, 1.0, -1.2, 0.2, -0.2, 0.4]
    target[gripper_index("right")] = 30.0
    for _ in range(100):  # 2 s
        obs = sim.step(target, render=False)
    assert np.abs(obs.joint_position[arm_slice("right")] - target[arm_slice("right")]).max() < 0.01
    assert obs.joint_position[gripper_index("right")] == pytest.approx(30.0, abs=1.0)
    assert obs.time == pytest.approx(2.0)
    with pytest.raises(ValueError, match="14 joint targets"):
        sim.step(np.zeros(12))
    with pytest.raises(ValueError, match="finite"):
        sim.step(np.full(14, np.nan))


def test_tracker_limits_target_speed():
    sim = SimRobot(NO_CAMERAS)
    sim.reset("cube_to_bowl", seed=0, render=False)
    target = home_position()
    target[0] += 1.0  # left_arm_joint1: +1 rad at once
    sim.step(target, render=False)  # 0.02 s
    # slewed at max_velocity 1.5 rad/s: at most 0.03 rad of target motion in 20 ms
    assert sim.joint_position()[0] < 0.035


@pytest.mark.parametrize("seed,side", [(4, "right"), (2, "left")])
def test_success_after_scripted_pick_and_place(kin, seed, side):
    sim = SimRobot(NO_CAMERAS)
    obs = sim.reset("cube_to_bowl", seed=seed, render=False)
    assert sim.layout.arm == side
    cube, bowl = obs.object_poses["red_cube"], obs.object_poses["bowl"]
    yaw = (_yaw(cube[3:]) + np.pi / 4) % (np.pi / 2) - np.pi / 4
    arm = Scripted(sim, kin, obs.joint_position)
    arm.go(cube[:3] + [0, 0, 0.12], 100, yaw)
    arm.go(cube[:3], 100, yaw)
    obs = arm.go(cube[:3], 0, yaw, steps=30)
    assert not obs.success  # cube on the table, in the closed gripper
    obs = arm.go(cube[:3] + [0, 0, 0.15], 0, yaw)
    assert obs.object_poses["red_cube"][2] > cube[2] + 0.12, "cube should have been lifted"
    above = np.array([bowl[0], bowl[1], bowl[2] + 0.15])
    obs = arm.go(above, 0, yaw, hold=50)
    assert np.linalg.norm(obs.object_poses["red_cube"][:2] - bowl[:2]) < 0.04
    assert not obs.success  # held above the bowl
    obs = arm.go(above, 100, yaw, steps=20, hold=50)  # release
    assert obs.success
    assert obs.object_poses["red_cube"][2] < bowl[2] + 0.045


def test_success_follows_the_cube_pose():
    sim = SimRobot(NO_CAMERAS)
    obs = sim.reset("cube_to_bowl", seed=2, perturbation="height", render=False)
    bowl = obs.object_poses["bowl"]
    assert bowl[2] == pytest.approx(
        sim.layout.workspace.table.height + sim.layout.platforms[0].height + 0.008, abs=2e-3
    )
    sim.set_object_pose("red_cube", bowl[:3] + [0.0, 0.0, 0.03])  # dropped into the raised bowl
    assert sim.in_target() and not sim.is_success()  # inside at once; success needs the 0.5 s rest
    for _ in range(30):  # 0.6 s
        obs = sim.step(sim.targets, render=False)
    assert obs.success and obs.in_target
    sim.set_object_pose("red_cube", bowl[:3] + [0.0, 0.0, 0.20])  # 20 cm above: not in it
    assert not sim.in_target() and not sim.is_success()
    sim.set_object_pose("red_cube", bowl[:3] + [0.12, 0.0, 0.03])  # beside the bowl
    assert not sim.in_target() and not sim.is_success()
    with pytest.raises(KeyError, match="no free object"):
        sim.set_object_pose("table", bowl[:3])


@pytest.mark.parametrize("pert", ["position", "distractor", "height", "all"])
def test_perturbed_scenes_contain_what_the_layout_says(pert):
    sim = SimRobot(NO_CAMERAS)
    obs = sim.reset("cube_to_bowl", seed=3, perturbation=pert, render=False)
    assert set(obs.object_poses) == set(sim.layout.object_names)
    for o in sim.layout.objects:  # every object settled where the layout put it (nothing fell or jumped)
        assert np.linalg.norm(obs.object_poses[o.name][:3] - np.array(o.pos)) < 0.01, o.name
    assert len(sim.layout.platforms) == (1 if pert in ("height", "all") else 0)


def test_render_sizes_per_camera_and_shadow_switch():
    cams = {"head": CameraConfig(320, 180), "wrist_left": CameraConfig(160, 120), "wrist_right": CameraConfig(96, 64)}
    sim = SimRobot(SimConfig(render=RenderConfig(cameras=cams)))
    obs = sim.reset("cube_to_bowl", seed=0)
    for k, c in cams.items():
        img = obs.images[k]
        assert img.shape == (c.height, c.width, 3) and img.dtype == np.uint8
        assert img.std() > 5, f"{k} looks blank"
    head = obs.images["head"].astype(int)
    red = (head[..., 0] > 150) & (head[..., 1] < 80) & (head[..., 2] < 80)
    assert red.sum() > 10, "the red cube should be visible from the head camera"
    assert set(sim.render(["head"])) == {"head"}
    with pytest.raises(KeyError, match="not configured"):
        sim.render(["chest"])
    lit = SimRobot(SimConfig(render=RenderConfig(cameras={"head": CameraConfig(320, 180)}, shadows=True)))
    shadowed = lit.reset("cube_to_bowl", seed=0).images["head"]
    assert not np.array_equal(shadowed, obs.images["head"])
    assert np.array_equal(lit.render(["head"])["head"], shadowed)  # rendering is deterministic
    sim.close()
    lit.close()


def test_snapshot_writes_the_three_cameras_side_by_side(tmp_path):
    from PIL import Image

    from atomvla_core.sim.snapshot import save_snapshot

    lines = save_snapshot("cube_to_bowl", 2, "height", tmp_path / "s.png", width=96, height=64)
    assert Image.open(tmp_path / "s.png").size == (3 * 96, 64)
    assert any("bowl_platform" in line for line in lines) and "put the red cube into the bowl" in lines[1]
    with pytest.raises(ValueError, match="png or .jpg"):
        save_snapshot("cube_to_bowl", 2, "none", tmp_path / "s.gif")
