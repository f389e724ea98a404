"""Pinocchio FK, Jacobians and the per-arm DLS IK."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from atomvla_core.robot import JOINT_NAMES, TORSO_DEFAULT, arm_slice, home_position, load_joint_limits
from atomvla_core.robot.kinematics import FRAME_NAMES, KIN_JOINT_NAMES, R1LiteKinematics, grasp_pose


@pytest.fixture(scope="module")
def kin() -> R1LiteKinematics:
    return R1LiteKinematics()


def _random_q(rng: np.random.Generator, margin: float = 0.05) -> np.ndarray:
    lim = load_joint_limits()
    return rng.uniform(lim.lower + margin, lim.upper - margin)


def test_jacobian_matches_finite_differences(kin) -> None:
    rng = np.random.default_rng(3)
    q = _random_q(rng)
    torso = TORSO_DEFAULT + 0.1
    eps = 1e-6
    for frame in FRAME_NAMES:
        J = kin.jacobian(frame, q, torso)
        assert J.shape == (6, len(KIN_JOINT_NAMES))
        T0 = kin.pose_se3(frame, q, torso)
        for i, name in enumerate(KIN_JOINT_NAMES):
            dq, dt = q.copy(), np.array(torso, float)
            if i < 14:
                dq[i] += eps
            else:
                dt[i - 14] += eps
            T1 = kin.pose_se3(frame, dq, dt)
            lin = (T1.translation - T0.translation) / eps
            ang = pin.log3(T1.rotation @ T0.rotation.T) / eps
            np.testing.assert_allclose(J[:3, i], lin, atol=1e-5, err_msg=f"{frame} d/d{name}")
            np.testing.assert_allclose(J[3:, i], ang, atol=1e-5, err_msg=f"{frame} d/d{name}")
    # the gripper entries of the 14-D vector move nothing, and each arm only moves its own frames
    J = kin.jacobian("left_grasp", q)
    assert not J[:, JOINT_NAMES.index("left_gripper")].any()
    assert not J[:, arm_slice("right")].any()
    np.testing.assert_allclose(kin.arm_jacobian("left", "left_grasp", q), J[:, arm_slice("left")])


def test_fk_ignores_gripper_values_and_depends_on_torso(kin) -> None:
    q = home_position()
    q2 = q.copy()
    q2[[6, 13]] = 0.0
    np.testing.assert_allclose(kin.pose("left_grasp", q), kin.pose("left_grasp", q2))
    assert (
        np.linalg.norm(kin.pose("left_grasp", q, TORSO_DEFAULT + 0.2)[:3, 3] - kin.pose("left_grasp", q)[:3, 3]) > 0.05
    )


@pytest.mark.parametrize("side", ["left", "right"])
def test_ik_reaches_random_reachable_targets(kin, side) -> None:
    """Targets are FK of random configurations; IK starts from the home pose."""
    rng = np.random.default_rng({"left": 11, "right": 12}[side])
    lim = load_joint_limits()
    sl = arm_slice(side)
    frame = f"{side}_grasp"
    n, solved = 25, 0
    for k in range(n):
        q_true = _random_q(rng)
        target = kin.pose(frame, q_true)
        r = kin.ik(side, target, home_position(), seed=k)
        assert np.all(r.q[sl] >= lim.lower[sl]) and np.all(r.q[sl] <= lim.upper[sl])
        other = arm_slice("right" if side == "left" else "left")
        np.testing.assert_array_equal(r.q[other], home_position()[other])  # other arm untouched
        # the reported error is the true error at the returned q
        T = kin.pose(frame, r.q)
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) == pytest.approx(r.pos_err, abs=1e-9)
        if r.success:
            solved += 1
            assert r.pos_err < 1e-3 and r.rot_err < 1e-2
    assert solved == n, f"IK solved {solved}/{n} reachable targets"


def test_ik_top_down_grasps_over_the_table(kin) -> None:
    """The default torso pose lets each arm grasp top-down on a table at z=0.72 (README workspace)."""
    q = home_position()
    for side, ys in (("left", (0.05, 0.2, 0.4)), ("right", (-0.05, -0.2, -0.4))):
        for x in (0.35, 0.45, 0.55):
            for y in ys:
                for z in (0.74, 0.89):
                    r = kin.ik(side, grasp_pose([x, y, z]), q)
                    assert r.success, (side, x, y, z, r.pos_err, r.rot_err)


def test_ik_reports_failure_for_unreachable_target(kin) -> None:
    r = kin.ik("left", grasp_pose([2.0, 0.0, 0.8]), home_position(), restarts=2)
    assert not r.success
    assert r.pos_err > 0.5


def test_ik_other_frame_and_bad_inputs(kin) -> None:
    q = home_position()
    target = kin.pose("right_gripper_link", _random_q(np.random.default_rng(5), margin=0.3))
    r = kin.ik("right", target, q, frame="right_gripper_link")
    assert r.success and r.pos_err < 1e-3
    with pytest.raises(ValueError, match="not on the left arm"):
        kin.ik("left", target, q, frame="right_gripper_link")
    with pytest.raises(ValueError, match="side must be"):
        kin.ik("middle", target, q)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="14-D"):
        kin.pose("left_grasp", np.zeros(12))
    with pytest.raises(ValueError, match="torso"):
        kin.pose("left_grasp", q, torso=[0.0, 0.0])
    with pytest.raises(ValueError, match="unknown frame"):
        kin.pose("left_hand", q)
    with pytest.raises(ValueError, match="4x4"):
        kin.ik("left", np.eye(3), q)


def test_grasp_pose_is_a_rotation_pointing_down() -> None:
    for pitch, heading in ((np.pi / 2, 0.0), (1.2, 0.3), (0.0, -1.0)):
        T = grasp_pose([0.1, 0.2, 0.3], pitch, heading)
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert R[2, 0] == pytest.approx(-np.sin(pitch))  # approach axis tilted down by pitch
        assert R[2, 1] == pytest.approx(0.0)  # finger axis horizontal
        assert R[2, 2] >= -1e-12  # camera side up
