"""The MuJoCo scene: floor, lights, table, task objects, and the R1 Lite attached at the origin.

Composed with mujoco.MjSpec: the robot MJCF from robot_description is loaded as its own spec and
attached (not copied) into a world spec, so robot names (bodies = URDF links, joints, actuators,
cameras, sites) stay exactly as in robot_description. `SceneIndex` resolves the ids the
simulator needs once per compiled model.
"""

from __future__ import annotations

import math
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import mujoco
import numpy as np

from atomvla_core.robot import JOINT_NAMES, SIDES, arm_joint_names

from .layout import (
    BOWL_BOTTOM_THICKNESS,
    CABINET_HANDLE_REACH,
    FIXED_KINDS,
    MUG_HANDLE_BAR,
    MUG_TREE_BASE,
    ObjectSpec,
    Platform,
    TableConfig,
    TaskLayout,
)

ROBOT_ROOT_BODY = "base_link"
TORSO_JOINTS = ("torso_joint1", "torso_joint2", "torso_joint3")
# Camera key (Observation.images, topics.CAMERAS) -> camera name in the robot MJCF.
CAMERA_NAMES = {"head": "head_camera", "wrist_left": "wrist_left_camera", "wrist_right": "wrist_right_camera"}


def default_robot_mjcf() -> Path:
    from robot_description import MJCF_PATH

    if not Path(MJCF_PATH).is_file():
        raise FileNotFoundError(
            f"robot MJCF not found at {MJCF_PATH}; reinstall robot_description (pip install -e robot_description)"
        )
    return Path(MJCF_PATH)


@contextmanager
def _quiet_empty_prefix() -> Iterator[None]:
    """Attaching with an empty prefix keeps the robot's names; MuJoCo warns that such a spec may
    not round-trip through to_xml, which we never rely on."""
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: None if "empty prefix" in msg else warnings.warn(msg, stacklevel=2))
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*empty prefix.*")
            yield
    finally:
        mujoco.set_mju_user_warning(old)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _add_floor_and_lights(spec: mujoco.MjSpec) -> None:
    spec.add_texture(
        name="floor_grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.42, 0.44, 0.46],
        rgb2=[0.36, 0.38, 0.40],
        width=256,
        height=256,
    )
    spec.add_material(name="floor_mat", textures=["", "floor_grid"], texrepeat=[8, 8], reflectance=0.0)
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4, 4, 0.05], material="floor_mat")
    # One shadow-casting key light (shadows are switched per render) plus a soft fill.
    spec.worldbody.add_light(
        name="key_light",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.5, 0.6, 2.5],
        dir=[0.1, -0.3, -1.0],
        diffuse=[0.65, 0.65, 0.65],
        specular=[0.1, 0.1, 0.1],
        castshadow=True,
    )
    spec.worldbody.add_light(
        name="fill_light",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[1.5, -1.0, 2.0],
        dir=[-0.5, 0.4, -1.0],
        diffuse=[0.3, 0.3, 0.3],
        specular=[0, 0, 0],
        castshadow=False,
    )
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.2, 0.2, 0.2]


def _add_table(spec: mujoco.MjSpec, table: TableConfig) -> None:
    top_t = 0.04
    cx, cy = table.centre
    body = spec.worldbody.add_body(name="table", pos=[cx, cy, 0.0])
    body.add_geom(
        name="table_top",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[table.depth / 2, table.width / 2, top_t / 2],
        pos=[0, 0, table.height - top_t / 2],
        rgba=list(table.rgba),
        friction=[1.0, 0.005, 0.0001],
    )
    leg_h = (table.height - top_t) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.025, 0.025, leg_h],
                pos=[sx * (table.depth / 2 - 0.04), sy * (table.width / 2 - 0.04), leg_h],
                rgba=[0.3, 0.25, 0.2, 1],
                contype=0,
                conaffinity=0,
            )


def _add_platform(spec: mujoco.MjSpec, p: Platform, table_height: float) -> None:
    body = spec.worldbody.add_body(name=p.name, pos=[p.centre_xy[0], p.centre_xy[1], table_height + p.height / 2])
    body.add_geom(
        name=f"{p.name}_geom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[p.radius, p.height / 2, 0],
        rgba=list(p.rgba),
        friction=[1.0, 0.005, 0.0001],
    )


def _add_object(spec: mujoco.MjSpec, o: ObjectSpec) -> None:
    body = spec.worldbody.add_body(name=o.name, pos=list(o.pos), quat=_yaw_quat(o.yaw))
    if o.kind == "cabinet":  # fixed to the table; only its drawer moves
        _add_cabinet_geoms(body, o)
        return
    if o.kind == "mug_tree":  # fixed to the table
        _add_mug_tree_geoms(body, o)
        return
    body.add_freejoint(name=f"{o.name}_joint")
    common = dict(rgba=list(o.rgba), friction=[1.0, 0.01, 0.0005], condim=4)
    G = mujoco.mjtGeom
    if o.kind == "cube":
        h = o.size[0]
        body.add_geom(name=f"{o.name}_geom", type=G.mjGEOM_BOX, size=[h, h, h], mass=o.mass, **common)
    elif o.kind == "box":
        body.add_geom(name=f"{o.name}_geom", type=G.mjGEOM_BOX, size=list(o.size), mass=o.mass, **common)
    elif o.kind == "sphere":
        # condim 6: rolling friction, so a ball does not roll off the table forever
        body.add_geom(
            name=f"{o.name}_geom",
            type=G.mjGEOM_SPHERE,
            size=[o.size[0], 0, 0],
            mass=o.mass,
            **{**common, "condim": 6, "friction": [1.0, 0.01, 0.002]},
        )
    elif o.kind == "cylinder":
        body.add_geom(
            name=f"{o.name}_geom", type=G.mjGEOM_CYLINDER, size=[o.size[0], o.size[1], 0], mass=o.mass, **common
        )
    elif o.kind == "capsule":
        body.add_geom(
            name=f"{o.name}_geom",
            type=G.mjGEOM_CAPSULE,
            size=[o.size[0], o.size[1], 0],
            mass=o.mass,
            quat=[math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0],
            **{**common, "condim": 6, "friction": [1.0, 0.01, 0.002]},
        )
    elif o.kind == "bowl":
        _add_bowl_geoms(body, o, common)
    elif o.kind == "basket":
        _add_basket_geoms(body, o, common)
    elif o.kind == "mug":
        _add_mug_geoms(body, o, common)
    else:
        raise ValueError(f"object {o.name!r}: unknown kind {o.kind!r}")


def _add_bowl_geoms(body: mujoco.MjsBody, o: ObjectSpec, common: dict) -> None:
    """A round bowl from primitives: a bottom disc and a ring of 16 wall boxes. The body origin is
    the centre of the inner bottom surface (what the success check measures against)."""
    inner_r, wall_h, t = o.size
    n_walls = 16
    m_each = o.mass / (n_walls + 1)
    body.add_geom(
        name=f"{o.name}_bottom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[inner_r + t, BOWL_BOTTOM_THICKNESS / 2, 0],
        pos=[0, 0, -BOWL_BOTTOM_THICKNESS / 2],
        mass=m_each,
        **common,
    )
    r_mid = inner_r + t / 2
    half_len = math.pi * (inner_r + t) / n_walls * 1.08  # slight overlap: no gaps between segments
    for k in range(n_walls):
        a = 2 * math.pi * k / n_walls
        # walls stand on the bottom disc (z = 0 up to the rim): only the disc touches the table
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[t / 2, half_len, wall_h / 2],
            pos=[r_mid * math.cos(a), r_mid * math.sin(a), wall_h / 2],
            quat=_yaw_quat(a),
            mass=m_each,
            **common,
        )


def _add_basket_geoms(body: mujoco.MjsBody, o: ObjectSpec, common: dict) -> None:
    """An open rectangular basket: a bottom plate and four walls standing on it. The body origin is
    the centre of the inner bottom surface, x along the basket's length."""
    hx, hy, wall_h, t = o.size
    m_each = o.mass / 5
    body.add_geom(
        name=f"{o.name}_bottom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[hx + t, hy + t, BOWL_BOTTOM_THICKNESS / 2],
        pos=[0, 0, -BOWL_BOTTOM_THICKNESS / 2],
        mass=m_each,
        **common,
    )
    for sx in (-1, 1):  # the long walls cover the corners
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx + t, t / 2, wall_h / 2],
            pos=[0, sx * (hy + t / 2), wall_h / 2],
            mass=m_each,
            **common,
        )
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[t / 2, hy, wall_h / 2],
            pos=[sx * (hx + t / 2), 0, wall_h / 2],
            mass=m_each,
            **common,
        )


MUG_HANDLE_HALF_WIDTH = 0.006  # the handle's bars along the mug's y (the hole's axis)
MUG_HANDLE_BOTTOM = 0.02  # the hole's lower edge above the mug's inner bottom
MUG_HANDLE_MASS = 0.1  # the handle's share of the mug's mass


def mug_handle_hole(o: ObjectSpec) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x, z) ranges of the mug handle's hole in the mug's frame (its axis is the mug's y): where a
    peg must pass for the mug to hang."""
    r, _, _, w, hh = o.size
    return (r, r + w), (MUG_HANDLE_BOTTOM, MUG_HANDLE_BOTTOM + hh)


def _mug_handle_bars(o: ObjectSpec) -> list[tuple[str, list[float], list[float]]]:
    """(name suffix, half sizes, centre) of the handle's three boxes, in the mug's frame."""
    r, _, t, _, _ = o.size
    b, hy = MUG_HANDLE_BAR, MUG_HANDLE_HALF_WIDTH
    (_, x1), (z0, z1) = mug_handle_hole(o)
    arm_x0 = r - t / 2  # the horizontal bars start inside the wall: no gap for a peg to wedge in
    bars = [
        (name, [(x1 + b - arm_x0) / 2, hy, b / 2], [(x1 + b + arm_x0) / 2, 0.0, z])
        for name, z in (("bottom", z0 - b / 2), ("top", z1 + b / 2))
    ]
    bars.append(("outer", [b / 2, hy, (z1 - z0) / 2 + b], [x1 + b / 2, 0.0, (z0 + z1) / 2]))
    return bars


def mug_centre_of_mass(o: ObjectSpec) -> np.ndarray:
    """The mug's centre of mass in its frame (as _add_mug_geoms distributes the mass): where the
    expert puts its pinch axis, so the mug neither swings about it nor tilts in the grasp."""
    _, h, _, _, _ = o.size
    body_mass = (1 - MUG_HANDLE_MASS) / 17  # the bottom disc and each of the 16 walls
    com = body_mass * np.array([0.0, 0.0, -BOWL_BOTTOM_THICKNESS / 2]) + 16 * body_mass * np.array([0.0, 0.0, h / 2])
    for _, _, centre in _mug_handle_bars(o):
        com += MUG_HANDLE_MASS / 3 * np.asarray(centre)
    return com


def _add_mug_geoms(body: mujoco.MjsBody, o: ObjectSpec, common: dict) -> None:
    """A cup from primitives: a bottom disc, 16 wall boxes and a loop handle of three bars on +x
    (mug_handle_hole). The body origin is the centre of the inner bottom surface, like a bowl's."""
    r, h, t, w, hh = o.size
    if MUG_HANDLE_BOTTOM + hh + MUG_HANDLE_BAR > h:
        raise ValueError(f"mug {o.name!r}: a {hh} m handle hole does not fit under its {h} m rim")
    n_walls = 16
    m_wall = (1 - MUG_HANDLE_MASS) * o.mass / (n_walls + 1)
    m_bar = MUG_HANDLE_MASS * o.mass / 3
    body.add_geom(
        name=f"{o.name}_bottom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, BOWL_BOTTOM_THICKNESS / 2, 0],
        pos=[0, 0, -BOWL_BOTTOM_THICKNESS / 2],
        mass=m_wall,
        **common,
    )
    r_mid = r - t / 2
    half_len = math.pi * r / n_walls * 1.08
    for k in range(n_walls):
        a = 2 * math.pi * k / n_walls
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[t / 2, half_len, h / 2],
            pos=[r_mid * math.cos(a), r_mid * math.sin(a), h / 2],
            quat=_yaw_quat(a),
            mass=m_wall,
            **common,
        )
    for name, size, centre in _mug_handle_bars(o):
        body.add_geom(
            name=f"{o.name}_handle_{name}", type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=centre, mass=m_bar, **common
        )


MUG_TREE_POST = 0.01  # radius of a mug tree's post


def mug_tree_peg(o: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """(root, tip) of the mug tree's peg axis in the tree's frame: the peg leaves the post towards -x,
    tilted up by size[3]."""
    length, height, _, tilt = o.size
    root = np.array([-MUG_TREE_POST, 0.0, height])
    return root, root + length * np.array([-math.cos(tilt), 0.0, math.sin(tilt)])


def _add_mug_tree_geoms(body: mujoco.MjsBody, o: ObjectSpec) -> None:
    """A mug tree: a square base plate, a post and one peg (a capsule, so its tip is round)."""
    _, height, peg_r, _ = o.size
    wood = dict(rgba=list(o.rgba), friction=[1.0, 0.01, 0.0005], condim=4)
    plate = 0.006
    body.add_geom(
        name=f"{o.name}_base",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[MUG_TREE_BASE, MUG_TREE_BASE, plate],
        pos=[0, 0, plate],
        **wood,
    )
    top = height + 0.03
    body.add_geom(
        name=f"{o.name}_post",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[MUG_TREE_POST, (top - 2 * plate) / 2, 0],
        pos=[0, 0, 2 * plate + (top - 2 * plate) / 2],
        **wood,
    )
    root, tip = mug_tree_peg(o)
    body.add_geom(
        name=f"{o.name}_peg",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*(root + [MUG_TREE_POST, 0, 0]), *tip],
        size=[peg_r, 0, 0],
        **wood,
    )


CABINET_WALL = 0.008
CABINET_GAP = 0.004  # between the drawer and the chest: they never touch, the slide joint carries it


def cabinet_drawer_interior(o: ObjectSpec) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """(x, y, z) ranges of the space inside the drawer, in the drawer body's frame (which is the
    cabinet's frame when the drawer is closed): what a success check measures an object against."""
    hx, hy, h, _ = o.size
    t, g = CABINET_WALL, CABINET_GAP
    inner_hy = hy - 2 * t - g
    return (-hx + t, hx - 2 * t - g), (-inner_hy, inner_hy), (2 * t + g, h - t - g)


def cabinet_handle_point(o: ObjectSpec) -> tuple[float, float, float]:
    """Centre of the drawer's handle bar, in the drawer body's frame."""
    hx, _, h, _ = o.size
    t, g = CABINET_WALL, CABINET_GAP
    return (-hx - CABINET_HANDLE_REACH + 0.006, 0.0, t + g + (h - 2 * t - 2 * g) / 2)


def _add_cabinet_geoms(body: mujoco.MjsBody, o: ObjectSpec) -> None:
    """A chest of one drawer, open towards -x: bottom, top, two sides and a back; the drawer (a
    tray with a tall front plate and a bar handle standing CABINET_HANDLE_REACH in front of it)
    slides out along -x on `<name>_joint` by up to the travel."""
    hx, hy, h, travel = o.size
    t = CABINET_WALL
    box = mujoco.mjtGeom.mjGEOM_BOX
    shell = dict(type=box, rgba=list(o.rgba), friction=[1.0, 0.01, 0.0005], condim=4)
    body.add_geom(name=f"{o.name}_bottom", size=[hx, hy, t / 2], pos=[0, 0, t / 2], **shell)
    body.add_geom(name=f"{o.name}_top", size=[hx, hy, t / 2], pos=[0, 0, h - t / 2], **shell)
    for sy in (-1, 1):
        body.add_geom(size=[hx, t / 2, h / 2], pos=[0, sy * (hy - t / 2), h / 2], **shell)
    body.add_geom(size=[t / 2, hy - t, h / 2], pos=[hx - t / 2, 0, h / 2], **shell)

    drawer = body.add_body(name=f"{o.name}_drawer", pos=[0, 0, 0])
    drawer.add_joint(
        name=f"{o.name}_joint",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[1, 0, 0],
        range=[-travel, 0.0],
        limited=mujoco.mjtLimited.mjLIMITED_TRUE,
        damping=4.0,
        frictionloss=0.6,  # a drawer stays where it is let go
        armature=0.05,
    )
    (x0, x1), (y0, y1), (z0, z1) = cabinet_drawer_interior(o)
    front = [0.85 * c for c in o.rgba[:3]] + [1.0]
    tray = dict(type=box, rgba=front, friction=[1.0, 0.01, 0.0005], condim=4, mass=0.05)
    zb = z0 - t / 2  # the tray's bottom plate, under the interior
    wall_h = 0.7 * (z1 - z0)
    body_w = y1 + t
    drawer.add_geom(
        name=f"{o.name}_drawer_bottom", size=[(x1 - x0) / 2 + t, body_w, t / 2], pos=[(x0 + x1) / 2, 0, zb], **tray
    )
    drawer.add_geom(
        name=f"{o.name}_drawer_front",
        size=[t / 2, body_w, (z1 - zb + t / 2) / 2],
        pos=[x0 - t / 2, 0, (z1 + zb - t / 2) / 2],
        **tray,
    )
    drawer.add_geom(size=[t / 2, body_w, wall_h / 2], pos=[x1 + t / 2, 0, z0 + wall_h / 2], **tray)
    for sy in (-1, 1):
        drawer.add_geom(
            size=[(x1 - x0) / 2, t / 2, wall_h / 2], pos=[(x0 + x1) / 2, sy * (y1 + t / 2), z0 + wall_h / 2], **tray
        )
    hxp, _, hz = cabinet_handle_point(o)
    handle = dict(type=box, rgba=[0.2, 0.2, 0.22, 1.0], friction=[1.2, 0.01, 0.0005], condim=4, mass=0.02)
    drawer.add_geom(name=f"{o.name}_handle", size=[0.006, 0.045, 0.006], pos=[hxp, 0, hz], **handle)
    post = (x0 - t - (hxp + 0.006)) / 2
    for sy in (-1, 1):
        drawer.add_geom(size=[post, 0.004, 0.004], pos=[hxp + 0.006 + post, sy * 0.04, hz], **handle)


def compile_scene(spec: mujoco.MjSpec) -> mujoco.MjModel:
    with _quiet_empty_prefix():
        return spec.compile()


def build_scene_spec(
    layout: TaskLayout, robot_mjcf: str | Path | None = None, timestep: float = 0.002
) -> mujoco.MjSpec:
    """World spec for one episode layout, with the robot attached at the origin."""
    spec = mujoco.MjSpec()
    spec.modelname = f"atomvla_{layout.task}"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # stable with stiff position servos
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # less slip of a pinched object
    _add_floor_and_lights(spec)
    _add_table(spec, layout.workspace.table)
    for p in layout.platforms:
        _add_platform(spec, p, layout.workspace.table.height)
    for o in layout.objects:
        _add_object(spec, o)
    robot = mujoco.MjSpec.from_file(str(robot_mjcf or default_robot_mjcf()))
    if robot.worldbody.first_body() is None or robot.body(ROBOT_ROOT_BODY) is None:
        raise ValueError(f"robot MJCF {robot_mjcf}: no body {ROBOT_ROOT_BODY!r} in its worldbody")
    frame = spec.worldbody.add_frame(name="robot_mount", pos=[0, 0, 0])
    with _quiet_empty_prefix():
        spec.attach(robot, frame=frame, prefix="")
    return spec


@dataclass
class SceneIndex:
    """Ids and addresses in one compiled scene, resolved once (names -> indices)."""

    model: mujoco.MjModel
    layout: TaskLayout
    body: dict[str, int]  # task objects, cabinets' drawers (<name>_drawer), platforms and the table
    geom_is_robot: np.ndarray  # (ngeom,) bool
    arm_qpos: dict[str, np.ndarray]  # side -> 6 qpos addresses
    arm_dof: dict[str, np.ndarray]
    finger_qpos: dict[str, int]  # side -> qpos address of <side>_gripper_finger_joint1
    finger_dof: dict[str, int]
    torso_qpos: np.ndarray
    torso_dof: np.ndarray
    torso_actuators: np.ndarray
    actuators14: np.ndarray  # actuator ids in JOINT_NAMES order
    object_qpos: dict[str, int]  # free-joint qpos address of each free object (not FIXED_KINDS)
    object_dof: dict[str, int]
    cameras: dict[str, int]  # camera key -> id
    drawer_qpos: dict[str, int] = field(default_factory=dict)  # cabinet -> its slide joint's qpos address
    drawer_dof: dict[str, int] = field(default_factory=dict)

    @classmethod
    def build(cls, model: mujoco.MjModel, layout: TaskLayout) -> "SceneIndex":
        def need(obj: mujoco.mjtObj, name: str, what: str) -> int:
            i = mujoco.mj_name2id(model, obj, name)
            if i < 0:
                raise ValueError(f"robot MJCF has no {what} {name!r} (robot_description contract)")
            return i

        J, A, B = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY
        root = need(B, ROBOT_ROOT_BODY, "body")
        geom_is_robot = model.body_rootid[model.geom_bodyid] == root
        arm_qpos, arm_dof, finger_qpos, finger_dof = {}, {}, {}, {}
        for side in SIDES:
            ids = [need(J, n, "joint") for n in arm_joint_names(side)]
            arm_qpos[side] = model.jnt_qposadr[ids].copy()
            arm_dof[side] = model.jnt_dofadr[ids].copy()
            f = need(J, f"{side}_gripper_finger_joint1", "joint")
            finger_qpos[side], finger_dof[side] = int(model.jnt_qposadr[f]), int(model.jnt_dofadr[f])
        torso = [need(J, n, "joint") for n in TORSO_JOINTS]
        cabinets = [o.name for o in layout.objects if o.kind == "cabinet"]
        names = (*layout.object_names, *(f"{c}_drawer" for c in cabinets), *(p.name for p in layout.platforms), "table")
        bodies = {n: need(B, n, "body") for n in names}
        fixed = [o.name for o in layout.objects if o.kind in FIXED_KINDS]
        obj_j = {o: need(J, f"{o}_joint", "joint") for o in layout.object_names if o not in fixed}
        drawer_j = {c: need(J, f"{c}_joint", "joint") for c in cabinets}
        return cls(
            model=model,
            layout=layout,
            body=bodies,
            geom_is_robot=geom_is_robot,
            arm_qpos=arm_qpos,
            arm_dof=arm_dof,
            finger_qpos=finger_qpos,
            finger_dof=finger_dof,
            torso_qpos=model.jnt_qposadr[torso].copy(),
            torso_dof=model.jnt_dofadr[torso].copy(),
            torso_actuators=np.array([need(A, n, "actuator") for n in TORSO_JOINTS]),
            actuators14=np.array([need(A, n, "actuator") for n in JOINT_NAMES]),
            object_qpos={o: int(model.jnt_qposadr[j]) for o, j in obj_j.items()},
            object_dof={o: int(model.jnt_dofadr[j]) for o, j in obj_j.items()},
            cameras={k: need(mujoco.mjtObj.mjOBJ_CAMERA, n, "camera") for k, n in CAMERA_NAMES.items()},
            drawer_qpos={c: int(model.jnt_qposadr[j]) for c, j in drawer_j.items()},
            drawer_dof={c: int(model.jnt_dofadr[j]) for c, j in drawer_j.items()},
        )

    def robot_touches(self, data: mujoco.MjData, body_id: int) -> bool:
        """True if any robot geom is in contact with a geom of `body_id`."""
        n = data.ncon
        if n == 0:
            return False
        g = data.contact.geom[:n]
        b = self.model.geom_bodyid[g]
        r = self.geom_is_robot[g]
        return bool(np.any(((b[:, 0] == body_id) & r[:, 1]) | ((b[:, 1] == body_id) & r[:, 0])))

    def object_poses(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """Object name -> (7,) [x, y, z, qw, qx, qy, qz] in the world frame; a cabinet's drawer as
        `<cabinet>_drawer` beside the cabinet."""
        names = (*self.layout.object_names, *(f"{c}_drawer" for c in self.drawer_qpos))
        return {o: np.concatenate([data.xpos[self.body[o]], data.xquat[self.body[o]]]) for o in names}

    def drawer_opening(self, data: mujoco.MjData, cabinet: str) -> float:
        """How far the cabinet's drawer is pulled out (m, >= 0)."""
        return float(-data.qpos[self.drawer_qpos[cabinet]])
