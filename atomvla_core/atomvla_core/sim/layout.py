"""What a task puts on the table: objects, platforms, the table itself and the reachable regions.

A `TaskLayout` is plain data (no MuJoCo): the task samples it from a seed, a perturbation edits
it, and `scene.build_scene_spec` turns it into bodies. All positions are in the world frame, which
is the robot's base_link frame (the base is fixed at the origin; x forward, y left, z up).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import numpy as np

from atomvla_core.robot import Side

ObjectKind = Literal["cube", "bowl", "basket", "cabinet", "mug", "mug_tree", "cylinder", "sphere", "box", "capsule"]
# kinds fixed to the surface they stand on (no free joint: the robot cannot knock them over)
FIXED_KINDS = ("cabinet", "mug_tree")


@dataclass(frozen=True)
class Region:
    """Where an object centre may go on the table: an axis-aligned rectangle (world x, y in
    metres), optionally intersected with a disc (the arm's reach around its shoulder axis)."""

    x: tuple[float, float]
    y: tuple[float, float]
    reach_centre: tuple[float, float] | None = None
    reach_radius: float = 0.0

    def contains(self, xy: np.ndarray | tuple[float, float], margin: float = 0.0) -> bool:
        in_rect = (self.x[0] + margin <= xy[0] <= self.x[1] - margin) and (
            self.y[0] + margin <= xy[1] <= self.y[1] - margin
        )
        if not in_rect or self.reach_centre is None:
            return in_rect
        return math.hypot(xy[0] - self.reach_centre[0], xy[1] - self.reach_centre[1]) <= self.reach_radius - margin

    def sample(self, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
        for _ in range(1000):  # rejection sampling: deterministic for a given rng state
            xy = np.array(
                [
                    rng.uniform(self.x[0] + margin, self.x[1] - margin),
                    rng.uniform(self.y[0] + margin, self.y[1] - margin),
                ]
            )
            if self.contains(xy, margin):
                return xy
        raise ValueError(f"region {self} is empty with margin {margin}")


@dataclass(frozen=True)
class TableConfig:
    """A table in front of the robot. `front_x` is the edge facing the robot."""

    front_x: float = 0.34
    depth: float = 0.60
    width: float = 1.20
    height: float = 0.72
    rgba: tuple[float, float, float, float] = (0.62, 0.48, 0.34, 1.0)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.front_x + self.depth / 2, 0.0)

    @property
    def top_region(self) -> Region:
        return Region(x=(self.front_x, self.front_x + self.depth), y=(-self.width / 2, self.width / 2))


# Shoulder (arm_joint1) axes at the default torso pose, in the world (base_link) frame.
SHOULDER_XY = {"left": (0.092, 0.335), "right": (0.092, -0.335)}


@dataclass(frozen=True)
class Workspace:
    """Where task object centres may go. With the gripper pointing down (any yaw within +-35 deg),
    the arm of that side reaches every point of its region from the table top up to 22 cm above
    it at the default torso pose: IK fails first at ~0.525 m from the shoulder axis, so `nominal`
    keeps 0.48 m and `extended` (where a position shift may move objects) 0.51 m. Checked in
    tests/unit/test_sim_workspace.py. Regions stay clear of the table edge by a bowl radius."""

    table: TableConfig = field(default_factory=TableConfig)
    left: Region = Region(x=(0.43, 0.62), y=(0.04, 0.48), reach_centre=SHOULDER_XY["left"], reach_radius=0.48)
    right: Region = Region(x=(0.43, 0.62), y=(-0.48, -0.04), reach_centre=SHOULDER_XY["right"], reach_radius=0.48)
    left_extended: Region = Region(x=(0.42, 0.64), y=(0.0, 0.52), reach_centre=SHOULDER_XY["left"], reach_radius=0.51)
    right_extended: Region = Region(
        x=(0.42, 0.64), y=(-0.52, 0.0), reach_centre=SHOULDER_XY["right"], reach_radius=0.51
    )

    def region(self, side: Side, extended: bool = False) -> Region:
        if side == "left":
            return self.left_extended if extended else self.left
        return self.right_extended if extended else self.right


@dataclass(frozen=True)
class ObjectSpec:
    """One object. `pos` is the body origin in the world: the centre for cube/box/sphere/cylinder/
    capsule, the centre of the inner bottom surface for a bowl or basket. `size` depends on `kind`:
    cube (half edge,), box (hx, hy, hz), sphere (r,), cylinder (r, half height),
    capsule (r, half length) lying along x, bowl (inner radius, wall height, wall thickness),
    basket (inner half length along its x, inner half width, wall height, wall thickness),
    cabinet (half depth along its x, half width, height, drawer travel): a fixed chest with one
    drawer that opens towards its -x face (the robot's side at yaw 0); `pos` is the centre of its
    base on the surface it stands on, and the drawer is a body `<name>_drawer` on a slide joint
    `<name>_joint` (sim/scene.py);
    mug (outer radius, height, wall thickness, handle hole width, handle hole height): a cup with a
    loop handle on its +x side whose hole's axis is the mug's y; `pos` as a bowl's;
    mug_tree (peg length, peg height above the base, peg radius, peg tilt up in rad): a fixed stand,
    a post with one peg pointing along its -x from the post (the robot's side at yaw 0); `pos` is
    the centre of its base plate on the surface (sim/scene.py mug_tree_peg gives the peg's axis)."""

    name: str
    kind: ObjectKind
    description: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    yaw: float
    rgba: tuple[float, float, float, float]
    mass: float

    @property
    def footprint_radius(self) -> float:
        """Radius of a circle on the table that covers the object (for non-overlapping placement)."""
        if self.kind == "cube":
            return self.size[0] * math.sqrt(2)
        if self.kind == "box":
            return math.hypot(self.size[0], self.size[1])
        if self.kind == "bowl":
            return self.size[0] + self.size[2]
        if self.kind == "basket":
            return math.hypot(self.size[0] + self.size[3], self.size[1] + self.size[3])
        if self.kind == "capsule":
            return self.size[0] + self.size[1]
        if self.kind == "cabinet":  # about `pos`, covering the drawer pulled fully open and its handle
            return math.hypot(self.size[0] + self.size[3] + CABINET_HANDLE_REACH, self.size[1])
        if self.kind == "mug":  # the handle sticks out hole width + bar beyond the wall
            return self.size[0] + self.size[3] + MUG_HANDLE_BAR
        if self.kind == "mug_tree":  # the base plate (the peg overhangs it: see base_radius)
            return max(MUG_TREE_BASE, self.size[0] * math.cos(self.size[3]) + self.size[2])
        return self.size[0]

    @property
    def base_radius(self) -> float:
        """Radius of a circle covering what stands on the surface (a cabinet without its drawer
        pulled out): the size of a platform raising the object."""
        if self.kind == "cabinet":
            return math.hypot(self.size[0], self.size[1])
        if self.kind == "mug_tree":
            return MUG_TREE_BASE * math.sqrt(2)
        return self.footprint_radius

    @property
    def bottom_offset(self) -> float:
        """Height of `pos` above the surface the object rests on."""
        if self.kind == "cube":
            return self.size[0]
        if self.kind == "box":
            return self.size[2]
        if self.kind in ("sphere", "capsule"):
            return self.size[0]
        if self.kind == "cylinder":
            return self.size[1]
        if self.kind in FIXED_KINDS:
            return 0.0
        return BOWL_BOTTOM_THICKNESS  # bowl, basket, mug: pos is on top of its bottom plate

    @property
    def is_container(self) -> bool:
        return self.kind in ("bowl", "basket")

    def moved_to(self, xy: np.ndarray | tuple[float, float], surface_z: float) -> "ObjectSpec":
        return replace(self, pos=(float(xy[0]), float(xy[1]), float(surface_z + self.bottom_offset)))

    @property
    def xy(self) -> np.ndarray:
        return np.array(self.pos[:2])


BOWL_BOTTOM_THICKNESS = 0.008
CABINET_HANDLE_REACH = 0.05  # the drawer's handle stands this far in front of its front plate
MUG_HANDLE_BAR = 0.008  # thickness of the mug handle's bars
MUG_TREE_BASE = 0.05  # half side of a mug tree's square base plate


@dataclass(frozen=True)
class Platform:
    """A static round pedestal standing on the table (the raised target of the `height`
    perturbation). Round, so its footprint is exactly the clearance circle used for placement."""

    name: str
    centre_xy: tuple[float, float]
    radius: float
    height: float
    rgba: tuple[float, float, float, float] = (0.35, 0.38, 0.45, 1.0)


@dataclass(frozen=True)
class TaskLayout:
    task: str
    seed: int
    perturbation: str
    arm: Side
    instruction: str
    objects: tuple[ObjectSpec, ...]
    workspace: Workspace = field(default_factory=Workspace)
    platforms: tuple[Platform, ...] = ()

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"layout has no object {name!r}; objects: {[o.name for o in self.objects]}")

    def with_object(self, obj: ObjectSpec) -> "TaskLayout":
        return replace(self, objects=tuple(obj if o.name == obj.name else o for o in self.objects))

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objects)

    def to_dict(self) -> dict:
        """JSON-able description (published on /sim/task_info, stored with episodes)."""
        d = asdict(self)
        d["objects"] = [asdict(o) for o in self.objects]
        d["platforms"] = [asdict(p) for p in self.platforms]
        return d


def far_enough(xy: np.ndarray, radius: float, others: list[tuple[np.ndarray, float]], gap: float) -> bool:
    """True if a circle (xy, radius) keeps `gap` clearance from every circle in `others`."""
    return all(np.linalg.norm(xy - o_xy) >= radius + o_r + gap for o_xy, o_r in others)
