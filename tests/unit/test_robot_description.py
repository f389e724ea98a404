"""The generated URDF/MJCF match the facts file and each other (frames to 1e-6 m)."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import yaml
from robot_description import JOINT_LIMITS_PATH, MJCF_PATH, ROOT, URDF_PATH

from atomvla_core.robot import JOINT_NAMES, TORSO_DEFAULT, TORSO_JOINT_NAMES, load_joint_limits
from atomvla_core.robot.kinematics import R1LiteKinematics

FACTS_PATH = ROOT / "config" / "r1lite_kinematics.yaml"
# The team's reference copy; a user's clone has only the project's copy and its recorded checksum.
SHARED_FACTS = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "r1lite_kinematics.yaml"
FACTS_SHA256 = FACTS_PATH.with_name(FACTS_PATH.name + ".sha256")


def _facts() -> tuple[dict[str, dict], dict[str, dict]]:
    doc = yaml.safe_load(FACTS_PATH.read_text())
    joints = {j["name"]: j for j in doc["joints"]}
    links = {}
    for side in ("left", "right"):
        for j in doc["arm_chain"]:
            j2 = {k: (v.replace("S_", f"{side}_") if isinstance(v, str) else v) for k, v in j.items()}
            joints[j2["name"]] = j2
    for name, v in doc["links"].items():
        for n in [name.replace("S_", f"{s}_") for s in ("left", "right")] if name.startswith("S_") else [name]:
            links[n] = v
    return joints, links


JOINTS, LINKS = _facts()
MOVING = {n: j for n, j in JOINTS.items() if j["type"] != "fixed"}
CAMERA_SITES = {
    "camera_head_left_link": "head_camera",
    "left_D405_link": "wrist_left_camera",
    "right_D405_link": "wrist_right_camera",
}
FRAME_SITES = {
    "left_gripper_link": "left_gripper_link_site",
    "right_gripper_link": "right_gripper_link_site",
    "left_grasp": "left_grasp_site",
    "right_grasp": "right_grasp_site",
    **{link: f"{link}_site" for link in CAMERA_SITES},
}


@pytest.fixture(scope="module")
def mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_path(str(MJCF_PATH))
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def kin() -> R1LiteKinematics:
    return R1LiteKinematics()


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    return pin.rpy.rpyToMatrix(r, p, y)


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_facts_copy_is_the_recorded_reference() -> None:
    """The facts file is byte for byte the reference it was copied from: its SHA-256 is the one
    recorded beside it (config/r1lite_kinematics.yaml.sha256), so an edit that is not a new copy of
    the reference fails here, in every clone. Where the team's reference is present (the dev
    workspace), it must have that checksum too: a changed reference means copy it again."""
    recorded, name = FACTS_SHA256.read_text().split()
    assert name == FACTS_PATH.name
    assert _sha256(FACTS_PATH) == recorded, f"{FACTS_PATH} differs from the reference recorded in {FACTS_SHA256}"
    if SHARED_FACTS.is_file():
        assert _sha256(SHARED_FACTS) == recorded, (
            f"{SHARED_FACTS} changed: copy it to {FACTS_PATH}, update the checksum"
        )


def test_generated_files_are_up_to_date() -> None:
    gen = ROOT / "scripts" / "generate.py"
    r = subprocess.run([sys.executable, str(gen), "--check"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_urdf_joints_equal_facts() -> None:
    robot = ET.parse(URDF_PATH).getroot()
    assert robot.get("name") == "r1lite"
    urdf = {j.get("name"): j for j in robot.findall("joint")}
    assert set(urdf) == set(JOINTS)
    for name, fact in JOINTS.items():
        j = urdf[name]
        assert j.get("type") == fact["type"], name
        assert j.find("parent").get("link") == fact["parent"]
        assert j.find("child").get("link") == fact["child"]
        o = j.find("origin")
        np.testing.assert_array_equal([float(v) for v in o.get("xyz").split()], fact["xyz"], err_msg=name)
        np.testing.assert_array_equal([float(v) for v in o.get("rpy").split()], fact["rpy"], err_msg=name)
        if "axis" in fact:
            np.testing.assert_array_equal([float(v) for v in j.find("axis").get("xyz").split()], fact["axis"])
        if "lower" in fact:
            lim = j.find("limit")
            for key in ("lower", "upper", "effort", "velocity"):
                assert float(lim.get(key)) == float(fact[key]), (name, key)
    links = {lk.get("name"): lk for lk in robot.findall("link")}
    for name, fact in LINKS.items():
        ine = links[name].find("inertial")
        assert float(ine.find("mass").get("value")) == fact["mass"]
        np.testing.assert_array_equal([float(v) for v in ine.find("origin").get("xyz").split()], fact["com"])
        i = ine.find("inertia")
        got = [float(i.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
        np.testing.assert_array_equal(got, fact["inertia"], err_msg=name)


def test_urdf_loads_in_pinocchio_with_facts_limits() -> None:
    model = pin.buildModelFromUrdf(str(URDF_PATH))
    for name, fact in MOVING.items():
        assert model.existJointName(name), name
        if fact["type"] == "continuous":
            continue
        jid = model.getJointId(name)
        iq = model.joints[jid].idx_q
        assert model.lowerPositionLimit[iq] == pytest.approx(fact["lower"], abs=1e-12)
        assert model.upperPositionLimit[iq] == pytest.approx(fact["upper"], abs=1e-12)
        assert model.velocityLimit[model.joints[jid].idx_v] == pytest.approx(fact["velocity"])


def test_mjcf_joints_bodies_inertials_equal_facts(mj) -> None:
    m, _ = mj
    assert mujoco.MjSpec.from_file(str(MJCF_PATH)).modelname == "r1lite"
    mj_joints = {m.joint(i).name for i in range(m.njnt)}
    assert mj_joints == set(MOVING)
    urdf_links = {lk.get("name") for lk in ET.parse(URDF_PATH).getroot().findall("link")}
    assert {m.body(i).name for i in range(1, m.nbody)} == urdf_links
    for name, fact in MOVING.items():
        j = m.joint(name)
        np.testing.assert_allclose(m.jnt_axis[j.id], fact["axis"], atol=1e-12)
        body = m.body(fact["child"])
        assert m.body(m.body_parentid[body.id]).name == fact["parent"]
        np.testing.assert_allclose(m.body_pos[body.id], fact["xyz"], atol=1e-12)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_quat[body.id])
        np.testing.assert_allclose(R.reshape(3, 3), _rpy(*fact["rpy"]), atol=1e-12)
        if fact["type"] == "continuous":
            assert not m.jnt_limited[j.id]
        else:
            np.testing.assert_allclose(m.jnt_range[j.id], [fact["lower"], fact["upper"]], atol=1e-12)
    assert m.opt.timestep == 0.002
    for name, fact in LINKS.items():
        b = m.body(name)
        assert m.body_mass[b.id] == pytest.approx(fact["mass"], rel=1e-12)
        np.testing.assert_allclose(m.body_ipos[b.id], fact["com"], atol=1e-12)
        ixx, ixy, ixz, iyy, iyz, izz = fact["inertia"]
        full = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b.id])
        R = R.reshape(3, 3)
        np.testing.assert_allclose(R @ np.diag(m.body_inertia[b.id]) @ R.T, full, atol=1e-9, err_msg=name)


def test_mjcf_contract_names(mj) -> None:
    m, _ = mj
    arm = [n for n in JOINT_NAMES if "gripper" not in n]
    actuators = [m.actuator(i).name for i in range(m.nu)]
    assert set(actuators) == set(TORSO_JOINT_NAMES) | set(JOINT_NAMES)
    for n in arm + list(TORSO_JOINT_NAMES):
        a = m.actuator(n)
        assert m.joint(m.actuator_trnid[a.id, 0]).name == n
        np.testing.assert_allclose(m.actuator_ctrlrange[a.id], m.jnt_range[m.joint(n).id])
    for side in ("left", "right"):
        a = m.actuator(f"{side}_gripper")
        assert m.joint(m.actuator_trnid[a.id, 0]).name == f"{side}_gripper_finger_joint1"
        np.testing.assert_allclose(m.actuator_ctrlrange[a.id], [0, 100])
        # full ctrl range maps onto the full finger stroke
        assert m.actuator_gear[a.id, 0] * 0.05 == pytest.approx(100.0)
    assert {m.camera(i).name for i in range(m.ncam)} == set(CAMERA_SITES.values())
    for link, cam in CAMERA_SITES.items():
        assert m.body(m.cam_bodyid[m.camera(cam).id]).name == link
    sites = {m.site(i).name for i in range(m.nsite)}
    assert set(FRAME_SITES.values()) <= sites


def test_robot_does_not_touch_itself_at_home(mj) -> None:
    m, d = mj
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    np.testing.assert_allclose([d.qpos[m.joint(n).qposadr[0]] for n in TORSO_JOINT_NAMES], TORSO_DEFAULT)


def _set_mj(m: mujoco.MjModel, d: mujoco.MjData, q14: np.ndarray, torso: np.ndarray) -> None:
    d.qpos[:] = 0.0
    for i, n in enumerate(JOINT_NAMES):
        if "gripper" not in n:
            d.qpos[m.joint(n).qposadr[0]] = q14[i]
    for i, n in enumerate(TORSO_JOINT_NAMES):
        d.qpos[m.joint(n).qposadr[0]] = torso[i]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)


def test_frames_agree_between_pinocchio_and_mujoco(mj, kin) -> None:
    """Gripper, grasp-centre and camera frames: URDF (pinocchio) vs MJCF sites/cameras."""
    m, d = mj
    lim = load_joint_limits()
    rng = np.random.default_rng(7)
    torso_lo = np.array([MOVING[n]["lower"] for n in TORSO_JOINT_NAMES])
    torso_hi = np.array([MOVING[n]["upper"] for n in TORSO_JOINT_NAMES])
    optical_to_mj = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera = optical frame turned pi about x
    worst_p, worst_r = 0.0, 0.0
    for _ in range(100):
        q = rng.uniform(lim.lower, lim.upper)
        t = rng.uniform(torso_lo, torso_hi)
        _set_mj(m, d, q, t)
        poses = kin.fk(q, t)
        for frame, site in FRAME_SITES.items():
            s = m.site(site).id
            worst_p = max(worst_p, np.linalg.norm(poses[frame][:3, 3] - d.site_xpos[s]))
            worst_r = max(worst_r, np.abs(poses[frame][:3, :3] - d.site_xmat[s].reshape(3, 3)).max())
        for link, cam in CAMERA_SITES.items():
            c = m.camera(cam).id
            worst_p = max(worst_p, np.linalg.norm(poses[link][:3, 3] - d.cam_xpos[c]))
            worst_r = max(worst_r, np.abs(poses[link][:3, :3] @ optical_to_mj - d.cam_xmat[c].reshape(3, 3)).max())
    assert worst_p < 1e-6
    assert worst_r < 1e-6


def test_cameras_look_where_the_robot_works(kin) -> None:
    """At the default pose the head looks down at the table ahead; wrist cameras look along the fingers."""
    from atomvla_core.robot import home_position

    poses = kin.fk(home_position())
    head = poses["camera_head_left_link"]
    axis = head[:3, 2]  # optical axis
    assert axis[0] > 0.2 and axis[2] < -0.8  # forward and steeply down
    assert head[:3, 0] @ np.array([0, -1.0, 0]) > 0.99  # image x = robot's right
    for side in ("left", "right"):
        g, c = poses[f"{side}_gripper_link"], poses[f"{side}_D405_link"]
        assert c[:3, 2] @ g[:3, 0] > 0.7  # looks roughly along the approach axis
        # ... and towards the grasp centre: the optical axis passes within 3 cm of it
        v = poses[f"{side}_grasp"][:3, 3] - c[:3, 3]
        assert np.linalg.norm(v - (v @ c[:3, 2]) * c[:3, 2]) < 0.03


def test_joint_limits_positions_equal_facts() -> None:
    lim = load_joint_limits(JOINT_LIMITS_PATH)
    for i, n in enumerate(JOINT_NAMES):
        if "gripper" in n:
            assert (lim.lower[i], lim.upper[i]) == (0.0, 100.0)
            continue
        assert lim.lower[i] == MOVING[n]["lower"] and lim.upper[i] == MOVING[n]["upper"], n
        assert lim.max_velocity[i] < MOVING[n]["velocity"] / 4  # safe limits well below motor maxima
