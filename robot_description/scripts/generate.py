#!/usr/bin/env python3
"""Generate the R1 Lite URDF and MJCF from the kinematics facts file.

    .venv/bin/python robot_description/scripts/generate.py            # writes both files
    .venv/bin/python robot_description/scripts/generate.py --check    # exit 1 if they are stale

Input:  robot_description/config/r1lite_kinematics.yaml (joint origins, axes, limits, inertials)
Output: robot_description/urdf/r1lite.urdf, robot_description/mjcf/r1lite.xml

Both files carry exactly the same joints (names, origins, axes, limits) and inertials; only the
MJCF adds simulation details (actuators, damping, armature, contacts, cameras, sites). Geometry
is primitive (boxes, cylinders, spheres in the URDF; capsules in the MJCF) and approximate.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from robot_description.geometry import (  # noqa: E402
    GRASP_CENTRE_IN_GRIPPER,
    HEAD_CAMERA_FOVY_DEG,
    PAD_HALF_SIZE,
    WRIST_CAMERA_FOVY_DEG,
)

FACTS = ROOT / "config" / "r1lite_kinematics.yaml"
URDF_OUT = ROOT / "urdf" / "r1lite.urdf"
MJCF_OUT = ROOT / "mjcf" / "r1lite.xml"
SIDES = ("left", "right")


# ----------------------------------------------------------------------------- facts
@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float] | None = None
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None


@dataclass
class Inertial:
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]  # ixx ixy ixz iyy iyz izz


@dataclass
class Facts:
    robot: str
    joints: list[Joint]
    inertials: dict[str, Inertial]
    links: list[str] = field(default_factory=list)


def _joint(d: dict) -> Joint:
    return Joint(
        name=d["name"],
        type=d["type"],
        parent=d["parent"],
        child=d["child"],
        xyz=tuple(float(v) for v in d["xyz"]),
        rpy=tuple(float(v) for v in d["rpy"]),
        axis=tuple(float(v) for v in d["axis"]) if "axis" in d else None,
        lower=float(d["lower"]) if "lower" in d else None,
        upper=float(d["upper"]) if "upper" in d else None,
        effort=float(d["effort"]) if "effort" in d else None,
        velocity=float(d["velocity"]) if "velocity" in d else None,
    )


def _sub(d: dict, side: str) -> dict:
    return {k: (v.replace("S_", f"{side}_") if isinstance(v, str) else v) for k, v in d.items()}


# The facts file has no inertials for the chassis modules (steer motor, wheel). Ours are rough
# estimates (a 1 kg steer housing, a 1.5 kg wheel of radius 0.06 m) so MuJoCo can move them.
EXTRA_INERTIALS = {
    **{f"steer_motor_link{i}": Inertial(1.0, (0.0, 0.0, -0.05), (2e-3, 0, 0, 2e-3, 0, 1e-3)) for i in (1, 2, 3)},
    **{f"wheel_motor_link{i}": Inertial(1.5, (0.0, 0.0, 0.0), (1.9e-3, 0, 0, 3.2e-3, 0, 1.9e-3)) for i in (1, 2, 3)},
}


def load_facts(path: Path = FACTS) -> Facts:
    doc = yaml.safe_load(path.read_text())
    joints = [_joint(j) for j in doc["joints"]]
    for side in SIDES:
        joints += [_joint(_sub(j, side)) for j in doc["arm_chain"]]
    inertials: dict[str, Inertial] = {}
    for name, v in doc["links"].items():
        names = [name.replace("S_", f"{s}_") for s in SIDES] if name.startswith("S_") else [name]
        for n in names:
            inertials[n] = Inertial(float(v["mass"]), tuple(map(float, v["com"])), tuple(map(float, v["inertia"])))
    for n, ine in EXTRA_INERTIALS.items():
        inertials.setdefault(n, ine)
    links = ["base_link"] + [j.child for j in joints]
    if len(set(links)) != len(links):
        raise ValueError(f"{path}: a link is the child of two joints")
    return Facts(robot=doc["robot"], joints=joints, inertials=inertials, links=links)


# ----------------------------------------------------------------------------- math
def rpy_to_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx  # URDF: fixed-axis roll, then pitch, then yaw


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), w >= 0."""
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
        q = [0.0] * 4
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_to_rpy(m: np.ndarray) -> tuple[float, float, float]:
    p = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if abs(m[2, 0]) < 1 - 1e-9:
        r = math.atan2(m[2, 1], m[2, 2])
        y = math.atan2(m[1, 0], m[0, 0])
    else:  # gimbal lock: put everything in yaw
        r = 0.0
        y = math.atan2(-m[0, 1], m[1, 1])
    return (r, p, y)


def z_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z onto the unit vector d."""
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    c = float(np.dot(z, d))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1 / (1 + c))


def f(x: float) -> str:
    """Shortest exact decimal for a float (round-trips), -0 printed as 0."""
    x = float(x)
    if x == 0:
        return "0"
    return repr(x)


def fs(v) -> str:
    return " ".join(f(x) for x in v)


def fq(q) -> str:
    """A computed quaternion, rounded to 12 decimals: the last bits of the trigonometry differ
    between CPUs (seen: two machines disagreed in the 16th digit), the files must not."""
    return fs(np.round(np.asarray(q, dtype=float), 12))


# ----------------------------------------------------------------------------- geometry
# Primitive shapes per link, in the link frame. kind: capsule (a, b, radius), box (pos, half,
# optional rpy), cylinder (a, b, radius). role: "body" collides with the world only; "pad"
# is a high-friction finger pad. The numbers are eyeballed from product photos and the joint
# offsets of the facts file; they are approximate.
@dataclass
class Shape:
    kind: str
    a: tuple[float, float, float] = (0, 0, 0)
    b: tuple[float, float, float] = (0, 0, 0)
    radius: float = 0.0
    pos: tuple[float, float, float] = (0, 0, 0)
    half: tuple[float, float, float] = (0, 0, 0)
    rpy: tuple[float, float, float] = (0, 0, 0)
    role: str = "body"
    rgba: str = "0.75 0.75 0.78 1"
    name: str | None = None


DARK = "0.22 0.22 0.25 1"
LIGHT = "0.82 0.82 0.85 1"
RUBBER = "0.08 0.08 0.08 1"


def shapes_for(link: str) -> list[Shape]:
    if link == "base_link":
        return [Shape("box", pos=(0.06, 0.0, 0.17), half=(0.27, 0.27, 0.06), rgba=DARK)]
    if link.startswith("steer_motor_link"):
        return [Shape("cylinder", a=(0, 0, -0.01), b=(0, 0, -0.07), radius=0.04, rgba=DARK)]
    if link.startswith("wheel_motor_link"):
        return [Shape("cylinder", a=(0, -0.025, 0), b=(0, 0.025, 0), radius=0.06, rgba=RUBBER)]
    if link in ("torso_link1", "torso_link2"):
        return [Shape("capsule", a=(0, 0, 0.0), b=(0, 0, 0.35), radius=0.06, rgba=LIGHT)]
    if link == "torso_link3":
        return [
            Shape("box", pos=(-0.03, 0.0, 0.09), half=(0.08, 0.26, 0.1), rgba=LIGHT),  # chest
            Shape("capsule", a=(-0.03, 0, 0.19), b=(-0.03, 0, 0.59), radius=0.025, rgba=DARK),  # neck
            Shape("box", pos=(0.02, 0.0, 0.632), half=(0.03, 0.09, 0.03), rgba=DARK),  # stereo head
        ]
    side, _, rest = link.partition("_")
    if side not in SIDES:
        return []
    if rest == "arm_base_link":
        return [Shape("cylinder", a=(0, 0, 0), b=(0, 0, 0.07), radius=0.045, rgba=DARK)]
    if rest == "arm_link1":
        return [Shape("capsule", a=(0, 0, 0.02), b=(0, 0.0, 0.05), radius=0.042, rgba=LIGHT)]
    if rest == "arm_link2":  # upper arm, 0.3 m along -x, centre line 3 cm towards -y
        return [Shape("capsule", a=(-0.02, -0.03, 0), b=(-0.28, -0.03, 0), radius=0.038, rgba=LIGHT)]
    if rest == "arm_link3":  # forearm to the wrist
        return [Shape("capsule", a=(0.02, -0.03, 0.005), b=(0.17, -0.03, 0.072), radius=0.032, rgba=LIGHT)]
    if rest == "arm_link4":
        return [Shape("capsule", a=(0.01, -0.03, 0.0), b=(0.075, -0.03, 0.04), radius=0.028, rgba=DARK)]
    if rest == "arm_link5":
        return [Shape("capsule", a=(0, 0, -0.01), b=(0, 0, -0.04), radius=0.026, rgba=DARK)]
    if rest == "arm_link6":
        return [Shape("cylinder", a=(0.0, 0, 0), b=(0.022, 0, 0), radius=0.03, rgba=DARK)]
    if rest == "gripper_link":  # palm housing behind the fingers
        return [Shape("box", pos=(-0.03, 0.0, 0.0), half=(0.03, 0.068, 0.025), rgba=DARK)]
    if rest == "D405_link":  # 42 x 42 x 23 mm, behind the lens (optical axis = +z)
        return [Shape("box", pos=(0.0, 0.0, -0.0125), half=(0.021, 0.021, 0.0115), rgba=RUBBER)]
    if rest.startswith("gripper_finger_link"):
        s = 1.0 if rest.endswith("1") else -1.0  # finger1 at +y moving +y; finger2 mirrored
        y_inner = -s * 0.013453  # gripper y = 0 in the finger frame, at zero travel
        z0 = -s * 0.00012059  # the finger origin's z offset: pads centred on the gripper axis
        px, hx, hy, hz = GRASP_CENTRE_IN_GRIPPER[0] - 0.03689, PAD_HALF_SIZE[0], PAD_HALF_SIZE[1], PAD_HALF_SIZE[2]
        return [
            # finger beam: from the palm (gripper x = 0) to the tip (x = 0.065), outside the pad
            Shape(
                "box",
                pos=(-0.03689 + 0.0325, y_inner + s * (2 * hy + 0.004), z0),
                half=(0.0325, 0.004, 0.012),
                rgba=DARK,
            ),
            Shape("box", pos=(px, y_inner + s * hy, z0), half=(hx, hy, hz), role="pad", rgba=RUBBER, name="pad"),
        ]
    return []


# ----------------------------------------------------------------------------- simulation
# Joint tracker emulation. The vendor's arm controller tracks position targets stiffly and with
# gravity compensation, so the MJCF uses position actuators (stiffness kp, force limit = the
# facts file's effort), damping close to critical for the link + armature inertia, and
# gravcomp on every moving body above the chassis (a held object is not compensated).
# Most of the arm damping sits in the servo (the position actuator's kv), not in the joint: the
# force limit then bounds kp * error - kv * velocity, as a servo's current limit does, so a joint
# at constant speed needs little force. As passive joint damping alone it had to be overcome by the
# limited actuator: shoulder joints (27 N m, 50 N m s/rad) topped out at 0.54 rad/s, below the
# 0.75 rad/s the expert plans, and lagged their command by up to 0.23 rad. The passive part
# (effort / damping >= 1.2 x the velocity limit) keeps a saturated step from overshooting.
@dataclass(frozen=True)
class Drive:
    kp: float
    damping: float  # passive joint damping [N m s/rad]
    armature: float
    kv: float = 0.0  # servo velocity gain [N m s/rad] (position actuator kv)


# Damping ~ 2 sqrt(kp * I) with I the joint-space inertia (link + armature) measured at the home
# keyframe (joint1 0.14-0.5, joint2 0.5, joint3 0.23, wrist 0.02-0.04 kg m^2): critically damped,
# no overshoot. Armature stands in for the reflected rotor inertia of the geared motors.
ARM_DRIVES = {
    1: Drive(kp=2000.0, damping=15.0, armature=0.1, kv=35.0),
    2: Drive(kp=2000.0, damping=25.0, armature=0.1, kv=35.0),
    3: Drive(kp=2000.0, damping=15.0, armature=0.1, kv=30.0),
    4: Drive(kp=400.0, damping=4.0, armature=0.02, kv=5.0),
    5: Drive(kp=400.0, damping=4.0, armature=0.02, kv=3.0),
    6: Drive(kp=400.0, damping=4.0, armature=0.02, kv=2.0),
}
TORSO_DRIVE = Drive(kp=5000.0, damping=500.0, armature=1.0)
# Gripper: ctrl in vendor units 0..100, actuator length = GEAR * finger travel [m] (0..100).
# Joint-space stiffness 1000 N/m: closing on a 4 cm cube from "0" squeezes with ~20 N per
# finger; force limit 30 N (the facts file allows 100 N; we stay gentle).
GRIPPER_GEAR = 100.0 / 0.05
GRIPPER_STIFFNESS_N_PER_M = 1000.0
GRIPPER_FORCE_N = 30.0
FINGER = Drive(kp=GRIPPER_STIFFNESS_N_PER_M / GRIPPER_GEAR**2, damping=20.0, armature=0.05)
CHASSIS_DAMPING = 5.0


def torso_default() -> tuple[float, float, float]:
    from robot_description.geometry import TORSO_DEFAULT

    return tuple(TORSO_DEFAULT)


# ----------------------------------------------------------------------------- URDF
def _urdf_shape(s: Shape, indent: str) -> list[str]:
    out: list[str] = []

    def geom(xyz, rpy, body: str) -> None:
        for tag in ("visual", "collision"):
            out.append(f"{indent}<{tag}>")
            out.append(f'{indent}  <origin xyz="{fs(xyz)}" rpy="{fs(rpy)}"/>')
            out.append(f"{indent}  <geometry>{body}</geometry>")
            out.append(f"{indent}</{tag}>")

    if s.kind == "box":
        geom(s.pos, s.rpy, f'<box size="{fs(2 * np.asarray(s.half))}"/>')
    else:
        a, b = np.asarray(s.a, float), np.asarray(s.b, float)
        rot = matrix_to_rpy(z_to(b - a))
        geom((a + b) / 2, rot, f'<cylinder radius="{f(s.radius)}" length="{f(np.linalg.norm(b - a))}"/>')
        if s.kind == "capsule":  # URDF has no capsule: cylinder + end spheres
            for p in (a, b):
                geom(p, (0, 0, 0), f'<sphere radius="{f(s.radius)}"/>')
    return out


def write_urdf(facts: Facts) -> str:
    L = [
        '<?xml version="1.0"?>',
        "<!-- Generated by robot_description/scripts/generate.py from config/r1lite_kinematics.yaml."
        " Do not edit by hand. -->",
        f'<robot name="{facts.robot}">',
    ]
    for link in facts.links:
        L.append(f'  <link name="{link}">')
        ine = facts.inertials.get(link)
        if ine is not None:
            ixx, ixy, ixz, iyy, iyz, izz = ine.inertia
            L += [
                "    <inertial>",
                f'      <origin xyz="{fs(ine.com)}" rpy="0 0 0"/>',
                f'      <mass value="{f(ine.mass)}"/>',
                f'      <inertia ixx="{f(ixx)}" ixy="{f(ixy)}" ixz="{f(ixz)}" iyy="{f(iyy)}" iyz="{f(iyz)}" izz="{f(izz)}"/>',
                "    </inertial>",
            ]
        for s in shapes_for(link):
            L += _urdf_shape(s, "    ")
        L.append("  </link>")
    for j in facts.joints:
        L.append(f'  <joint name="{j.name}" type="{j.type}">')
        L.append(f'    <parent link="{j.parent}"/>')
        L.append(f'    <child link="{j.child}"/>')
        L.append(f'    <origin xyz="{fs(j.xyz)}" rpy="{fs(j.rpy)}"/>')
        if j.axis is not None:
            L.append(f'    <axis xyz="{fs(j.axis)}"/>')
        if j.type in ("revolute", "prismatic"):
            L.append(
                f'    <limit lower="{f(j.lower)}" upper="{f(j.upper)}" effort="{f(j.effort)}" velocity="{f(j.velocity)}"/>'
            )
        L.append("  </joint>")
    L.append("</robot>")
    return "\n".join(L) + "\n"


# ----------------------------------------------------------------------------- MJCF
def _mj_geom(s: Shape, link: str) -> str:
    cls = "r1lite_pad" if s.role == "pad" else "r1lite_body"
    name = f' name="{link}_{s.name}"' if s.name else ""
    if s.kind == "box":
        q = "" if s.rpy == (0, 0, 0) else f' quat="{fq(matrix_to_quat(rpy_to_matrix(s.rpy)))}"'
        return f'<geom{name} class="{cls}" type="box" pos="{fs(s.pos)}"{q} size="{fs(s.half)}" rgba="{s.rgba}"/>'
    a, b = np.asarray(s.a, float), np.asarray(s.b, float)
    return f'<geom{name} class="{cls}" type="{s.kind}" fromto="{fs(a)} {fs(b)}" size="{f(s.radius)}" rgba="{s.rgba}"/>'


def _drive(j: Joint) -> Drive | None:
    if j.name.startswith("torso_joint"):
        return TORSO_DRIVE
    for side in SIDES:
        if j.name.startswith(f"{side}_arm_joint"):
            return ARM_DRIVES[int(j.name[-1])]
        if j.name.startswith(f"{side}_gripper_finger_joint"):
            return FINGER
    return None


def write_mjcf(facts: Facts, torso: tuple[float, float, float]) -> str:
    children: dict[str, list[Joint]] = {}
    for j in facts.joints:
        children.setdefault(j.parent, []).append(j)
    cam_quat = "0 1 0 0"  # optical (z forward, y down) -> MuJoCo camera (looks along -z, y up)

    L = [
        "<!-- Generated by robot_description/scripts/generate.py from config/r1lite_kinematics.yaml.",
        "     Do not edit by hand. Body names = URDF link names, joint names = URDF joint names. -->",
        f'<mujoco model="{facts.robot}">',
        '  <compiler angle="radian" autolimits="true"/>',
        '  <option timestep="0.002" integrator="implicitfast"/>',
        "  <default>",
        '    <default class="r1lite">',
        '      <joint damping="1" armature="0.01"/>',
        '      <site size="0.005" rgba="1 0 0 1" group="4"/>',
        '      <camera mode="fixed"/>',
        "      <!-- robot geoms collide with the world (contype 1 objects) but never with each other -->",
        '      <default class="r1lite_body">',
        '        <geom contype="2" conaffinity="1" condim="3" friction="0.8 0.005 0.0001" group="2"/>',
        "      </default>",
        '      <default class="r1lite_pad">',
        '        <geom contype="2" conaffinity="1" condim="4" friction="1.5 0.02 0.0002" priority="1"'
        ' solref="0.004 1" solimp="0.95 0.99 0.001" group="2"/>',
        "      </default>",
        "    </default>",
        "  </default>",
        "  <worldbody>",
    ]

    def body(link: str, joint: Joint | None, depth: int) -> None:
        ind = "  " * depth
        attrs = f'name="{link}"'
        if depth == 2:
            attrs += ' childclass="r1lite"'
        if joint is not None:
            attrs += f' pos="{fs(joint.xyz)}"'
            if any(joint.rpy):
                attrs += f' quat="{fq(matrix_to_quat(rpy_to_matrix(joint.rpy)))}"'
            moving_tree = not link.startswith(("steer", "wheel"))
            if moving_tree and link != "base_link":
                attrs += ' gravcomp="1"'
        L.append(f"{ind}<body {attrs}>")
        ine = facts.inertials.get(link)
        if ine is not None:
            ixx, ixy, ixz, iyy, iyz, izz = ine.inertia
            L.append(
                f'{ind}  <inertial pos="{fs(ine.com)}" mass="{f(ine.mass)}" fullinertia="{fs((ixx, iyy, izz, ixy, ixz, iyz))}"/>'
            )
        if joint is not None and joint.type != "fixed":
            kind = "slide" if joint.type == "prismatic" else "hinge"
            d = _drive(joint)
            extra = f' damping="{f(d.damping)}" armature="{f(d.armature)}"' if d else f' damping="{f(CHASSIS_DAMPING)}"'
            rng = f' range="{f(joint.lower)} {f(joint.upper)}"' if joint.type != "continuous" else ' limited="false"'
            L.append(f'{ind}  <joint name="{joint.name}" type="{kind}" axis="{fs(joint.axis)}"{rng}{extra}/>')
        for s in shapes_for(link):
            L.append(f"{ind}  {_mj_geom(s, link)}")
        for side in SIDES:
            if link == f"{side}_gripper_link":
                L.append(f'{ind}  <site name="{link}_site"/>')
                L.append(f'{ind}  <site name="{side}_grasp_site" pos="{fs(GRASP_CENTRE_IN_GRIPPER)}" rgba="0 1 0 1"/>')
            if link == f"{side}_D405_link":
                L.append(f'{ind}  <site name="{link}_site"/>')
                L.append(
                    f'{ind}  <camera name="wrist_{side}_camera" quat="{cam_quat}" fovy="{f(WRIST_CAMERA_FOVY_DEG)}"/>'
                )
        if link == "camera_head_left_link":
            L.append(f'{ind}  <site name="{link}_site"/>')
            L.append(f'{ind}  <camera name="head_camera" quat="{cam_quat}" fovy="{f(HEAD_CAMERA_FOVY_DEG)}"/>')
        for cj in children.get(link, []):
            body(cj.child, cj, depth + 1)
        L.append(f"{ind}</body>")

    body("base_link", None, 2)
    L.append("  </worldbody>")

    L.append("  <equality>")
    for side in SIDES:
        L.append(
            f'    <joint name="{side}_finger_coupling" joint1="{side}_gripper_finger_joint2"'
            f' joint2="{side}_gripper_finger_joint1" polycoef="0 -1 0 0 0" solref="0.005 1"/>'
        )
    L.append("  </equality>")

    L.append("  <actuator>")
    by_name = {j.name: j for j in facts.joints}
    for i, tj in enumerate(("torso_joint1", "torso_joint2", "torso_joint3")):
        j = by_name[tj]
        L.append(
            f'    <position name="{tj}" joint="{tj}" kp="{f(TORSO_DRIVE.kp)}" ctrlrange="{f(j.lower)} {f(j.upper)}"'
            f' forcerange="{f(-j.effort)} {f(j.effort)}"/>'
        )
    for side in SIDES:
        for k in range(1, 7):
            j = by_name[f"{side}_arm_joint{k}"]
            L.append(
                f'    <position name="{j.name}" joint="{j.name}" kp="{f(ARM_DRIVES[k].kp)}" kv="{f(ARM_DRIVES[k].kv)}"'
                f' ctrlrange="{f(j.lower)} {f(j.upper)}" forcerange="{f(-j.effort)} {f(j.effort)}"/>'
            )
        fr = GRIPPER_FORCE_N / GRIPPER_GEAR
        L.append(
            f'    <position name="{side}_gripper" joint="{side}_gripper_finger_joint1" gear="{f(GRIPPER_GEAR)}"'
            f' kp="{f(FINGER.kp)}" ctrlrange="0 100" forcerange="{f(-fr)} {f(fr)}"/>'
        )
    L.append("  </actuator>")

    # Home keyframe: torso at TORSO_DEFAULT, arms at spec.home_position(), grippers open. qpos is
    # in joint order of this file; a scene that adds joints after the robot keeps it valid.
    arm_home = (0.0, 1.2, -1.5, 0.0, 0.0, 0.0)
    qpos: list[float] = []
    for j in facts.joints:
        if j.type == "fixed":
            continue
        if j.name.startswith("torso_joint"):
            qpos.append(torso[int(j.name[-1]) - 1])
        elif "_arm_joint" in j.name:
            qpos.append(arm_home[int(j.name[-1]) - 1])
        elif j.name.endswith("finger_joint1"):
            qpos.append(0.05)
        elif j.name.endswith("finger_joint2"):
            qpos.append(-0.05)
        else:
            qpos.append(0.0)
    ctrl = list(torso) + (list(arm_home) + [100.0]) * 2
    L.append("  <keyframe>")
    L.append(f'    <key name="home" qpos="{fs(qpos)}" ctrl="{fs(ctrl)}"/>')
    L.append("  </keyframe>")
    L.append("</mujoco>")
    return "\n".join(L) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed files differ from a fresh generation")
    args = ap.parse_args()
    facts = load_facts()
    outputs = {URDF_OUT: write_urdf(facts), MJCF_OUT: write_mjcf(facts, torso_default())}
    stale = [p for p, text in outputs.items() if not p.is_file() or p.read_text() != text]
    if args.check:
        for p in stale:
            print(f"stale: {p.relative_to(ROOT.parent)} (run robot_description/scripts/generate.py)")
        return 1 if stale else 0
    for p, text in outputs.items():
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        print(f"wrote {p.relative_to(ROOT.parent)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
