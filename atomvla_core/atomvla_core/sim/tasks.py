"""Task registry: what to put on the table for a seed, the instruction, and the success check.

`make_layout(task, seed, perturbation)` is the one entry point: it samples the nominal layout
from `seed` (the same for every perturbation, so a perturbed episode differs from its nominal
twin only by the perturbation) and then applies the perturbation with its own seeded stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from atomvla_core.robot import Side

from .layout import ObjectSpec, TaskLayout, far_enough
from .perturbations import get_perturbation
from .scene import SceneIndex
from .hang_cup import HangCupTask
from .task_base import ArmChoice, Task, pose_matrix


RED_CUBE = ObjectSpec(
    name="red_cube",
    kind="cube",
    description="red cube",
    size=(0.02,),
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.85, 0.08, 0.08, 1.0),
    mass=0.05,
)
BOWL = ObjectSpec(
    name="bowl",
    kind="bowl",
    description="bowl",
    size=(0.065, 0.045, 0.008),
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.92, 0.92, 0.88, 1.0),
    mass=0.25,
)


@dataclass(frozen=True)
class PickPlaceTask(Task):
    """Put one object (`moved`) into a container (`target`: a bowl or a basket). The arm is the side
    the object is on (or fixed by `arm`); the container is placed within reach of the same arm.

    In target: the object's origin is inside the container (horizontally within its inner extent
    less `inside_margin`, vertically between the bottom and the rim, in the container's frame), the
    container is upright, and with `moved_upright` the object is too (a bowl nested in a bowl, not
    one lying tilted on the other's rim). `is_success` adds that no robot geom touches the object;
    SimRobot's success further needs it at rest there, released, for SuccessConfig.dwell_s
    (sim/success.py).

    The scripted expert (sim/expert.py) grasps the object `grasp_height` above its origin (a bowl by
    its walls, not its bottom) and releases it with that point `release_height` above the
    container's origin.
    """

    moved: ObjectSpec | None = None
    target: ObjectSpec | None = None
    moved_yaw: tuple[float, float] = (-math.pi / 4, math.pi / 4)
    target_yaw: tuple[float, float] = (0.0, 0.0)
    min_gap: float = 0.05  # clear table between object and container at reset
    inside_margin: float = 0.012
    moved_upright: bool = False
    grasp_height: float = 0.0
    release_height: float = 0.05
    release_opening: float = 100.0  # the expert's gripper value at release (vendor units)

    @property
    def prototypes(self) -> tuple[ObjectSpec, ...]:
        assert self.moved is not None and self.target is not None
        return (self.moved, self.target)

    def __post_init__(self) -> None:
        if self.moved is None or self.target is None or not self.target.is_container:
            raise ValueError(f"{self.name}: give a moved object and a container (bowl or basket) as target")
        object.__setattr__(self, "moved_object", self.moved.name)
        object.__setattr__(self, "target_object", self.target.name)

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        assert self.moved is not None and self.target is not None
        side: Side = self.arm if self.arm != "auto" else ("left" if rng.uniform() < 0.5 else "right")
        region = self.workspace.region(side)
        top = self.workspace.table.height
        obj_xy = region.sample(rng)
        obj = replace(self.moved.moved_to(obj_xy, top), yaw=float(rng.uniform(*self.moved_yaw)))
        for _ in range(200):
            tgt_xy = region.sample(rng)
            if far_enough(tgt_xy, self.target.footprint_radius, [(obj_xy, obj.footprint_radius)], self.min_gap):
                break
        else:  # the regions are sized so this cannot happen; fail loudly if someone shrinks them
            raise RuntimeError(f"{self.name}: no {self.target.name} position {self.min_gap} m clear of the object")
        tgt = self.target.moved_to(tgt_xy, top)
        if self.target_yaw != (0.0, 0.0):  # the nominal bowl draws no yaw: old seeds keep their layouts
            tgt = replace(tgt, yaw=float(rng.uniform(*self.target_yaw)))
        return TaskLayout(
            task=self.name,
            seed=seed,
            perturbation="none",
            arm=side,
            instruction=self.instruction,
            objects=(obj, tgt),
            workspace=self.workspace,
        )

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        obj_b = index.body[self.moved_object]
        tgt_b = index.body[self.target_object]
        spec = index.layout.object(self.target_object)
        rot = data.xmat[tgt_b].reshape(3, 3)
        if rot[2, 2] < 0.9:  # container tipped over
            return False
        if self.moved_upright and data.xmat[obj_b].reshape(3, 3)[2, 2] < 0.966:  # tilted > 15 deg
            return False
        p = rot.T @ (data.xpos[obj_b] - data.xpos[tgt_b])
        if spec.kind == "bowl":
            inner_r, wall_h, _ = spec.size
            inside = math.hypot(p[0], p[1]) <= inner_r - self.inside_margin
        else:  # basket
            hx, hy, wall_h, _ = spec.size
            inside = abs(p[0]) <= hx - self.inside_margin and abs(p[1]) <= hy - self.inside_margin
        return bool(inside and 0.0 < p[2] < wall_h)

    def expert_poses(self, poses: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(grasp aim, place target) 4x4 poses for PickPlaceExpert.plan, from SimRobot.object_poses()."""
        aim = pose_matrix(poses[self.moved_object])
        aim[:3, 3] += self.grasp_height * aim[:3, 2]
        return aim, pose_matrix(poses[self.target_object])

    def grasp_aim_index(self) -> int | None:
        return 0

    def expert_config(self, **overrides):
        """The ExpertConfig for this task (names for the subtask labels, release height)."""
        from .expert import ExpertConfig

        assert self.moved is not None and self.target is not None
        base = dict(
            object_name=self.moved.description,
            target_name=self.target.description,
            release_height=self.release_height,
            release_opening=self.release_opening,
        )
        return ExpertConfig(**{**base, **overrides})

    def make_expert(self, kin=None, rate_hz: float = 15.0):
        """The scripted expert of this task: `.plan(q, side, *expert_poses(poses), torso=...)`."""
        from .expert import PickPlaceExpert

        return PickPlaceExpert(kin, self.expert_config(rate_hz=rate_hz))


CABINET = ObjectSpec(
    name="cabinet",
    kind="cabinet",
    description="drawer",
    size=(0.08, 0.09, 0.10, 0.10),  # 16 cm deep, 18 cm wide, 10 cm tall, the drawer slides out 10 cm
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.93, 0.88, 0.75, 1.0),
    mass=1.0,
)


@dataclass(frozen=True)
class DrawerTask(Task):
    """A one-drawer cabinet on the table, its front facing the robot; without `item`, pull the
    drawer open (open_drawer); with it, open the drawer, put the item in and close it again
    (drawer_tidy, four atomic subtasks: only the subtask says which stage the robot is in).

    In target: open_drawer, the drawer is out by >= `open_min`; drawer_tidy, the item's centre is
    inside the drawer (between its walls, above its bottom, in the drawer's frame) and the drawer is
    shut to within `closed_max`. Success also needs the robot to have let go of the drawer and
    everything at rest for the dwell (sim/success.py).

    The cabinet stands where its handle is reachable closed and open (its centre `cabinet_x` from
    the robot, `cabinet_y` to the arm's side); drawer_tidy's item lies beside it on the outer side
    (away from the robot's centre line, where the arm's shoulder is), its centre `item_clearance` or
    more to the side of the cabinet's centre, clear of the drawer's sweep and of the platform the
    height perturbation puts the cabinet on (on the inner side the forearm reaches across the
    cabinet for it). drawer_tidy's expert approaches and lifts the item 20 cm: with the cabinet
    raised 5-10 cm the drawer's top edge is up to 19 cm above the table (docs/results.md).
    """

    cabinet: ObjectSpec = CABINET
    item: ObjectSpec | None = None
    pull: float = 0.09  # the expert pulls the drawer this far (1 cm short of its end stop)
    open_min: float = 0.07
    closed_max: float = 0.015
    cabinet_x: tuple[float, float] = (0.614, 0.654)  # the closed handle 0.49-0.53 m in front of the robot
    cabinet_y: tuple[float, float] = (0.12, 0.40)  # the left arm's; mirrored for the right
    cabinet_yaw: tuple[float, float] = (-0.15, 0.15)
    item_clearance: float = 0.19

    def __post_init__(self) -> None:
        object.__setattr__(self, "target_object", self.cabinet.name)
        object.__setattr__(self, "moved_object", self.item.name if self.item else self.cabinet.name)

    @property
    def prototypes(self) -> tuple[ObjectSpec, ...]:
        return (self.item, self.cabinet) if self.item is not None else (self.cabinet,)

    @property
    def drawer_body(self) -> str:
        return f"{self.cabinet.name}_drawer"

    # ---- layout
    def _cabinet_at(self, rng: np.random.Generator, side: Side, x: tuple[float, float]) -> ObjectSpec:
        sy = 1.0 if side == "left" else -1.0
        xy = (rng.uniform(*x), sy * rng.uniform(*self.cabinet_y))
        return replace(
            self.cabinet.moved_to(xy, self.workspace.table.height), yaw=float(rng.uniform(*self.cabinet_yaw))
        )

    def _item_beside(
        self,
        rng: np.random.Generator,
        side: Side,
        cab: ObjectSpec,
        near: np.ndarray | None = None,
        shift: tuple[float, float] = (0.0, 0.0),
    ) -> ObjectSpec | None:
        assert self.item is not None
        region = self.workspace.region(side, extended=near is not None)
        for _ in range(500):
            if near is None:
                xy = region.sample(rng)
            else:
                ang, d = rng.uniform(0, 2 * math.pi), rng.uniform(*shift)
                xy = near + d * np.array([math.cos(ang), math.sin(ang)])
                if not region.contains(xy):
                    continue
            outward = (xy[1] - cab.pos[1]) * (1.0 if side == "left" else -1.0)
            if outward >= self.item_clearance:
                return replace(
                    self.item.moved_to(xy, self.workspace.table.height),
                    yaw=float(rng.uniform(-math.pi / 4, math.pi / 4)),
                )
        return None

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        side: Side = self.arm if self.arm != "auto" else ("left" if rng.uniform() < 0.5 else "right")
        for _ in range(100):
            cab = self._cabinet_at(rng, side, self.cabinet_x)
            objects: tuple[ObjectSpec, ...] = (cab,)
            if self.item is not None:
                item = self._item_beside(rng, side, cab)
                if item is None:
                    continue
                objects = (item, cab)
            return TaskLayout(self.name, seed, "none", side, self.instruction, objects, self.workspace)
        raise RuntimeError(
            f"{self.name}: no room for the {self.item.description if self.item else ''} beside the cabinet"
        )

    def shift_objects(self, layout: TaskLayout, rng: np.random.Generator, shift) -> TaskLayout:
        """The position perturbation: the cabinet 6-10 cm along its row (x stays within 2 cm of its
        range, so the handle stays reachable), the item 6-10 cm, both under this task's rules; both
        drawn again where the cabinet's new spot leaves the item none."""
        for _ in range(20):
            shifted = self._shift_once(layout, rng, shift)
            if shifted is not None:
                return shifted
        raise RuntimeError(
            f"position perturbation: no spots for the {self.name} objects 6-10 cm from seed {layout.seed}'s"
        )

    def _shift_once(self, layout: TaskLayout, rng: np.random.Generator, shift) -> TaskLayout | None:
        cab = layout.object(self.cabinet.name)
        lo, hi = self.cabinet_x
        for _ in range(500):
            ang, d = rng.uniform(0, 2 * math.pi), rng.uniform(shift.min_shift, shift.max_shift)
            xy = cab.xy + d * np.array([math.cos(ang), math.sin(ang)])
            sy = 1.0 if layout.arm == "left" else -1.0
            if lo - 0.02 <= xy[0] <= hi + 0.02 and self.cabinet_y[0] - 0.04 <= sy * xy[1] <= self.cabinet_y[1] + 0.04:
                break
        else:
            return None
        moved = replace(cab, pos=(float(xy[0]), float(xy[1]), cab.pos[2]))
        layout = layout.with_object(moved)
        if self.item is not None:
            item = layout.object(self.item.name)
            new = self._item_beside(rng, layout.arm, moved, near=item.xy, shift=(shift.min_shift, shift.max_shift))
            if new is None:
                return None
            layout = layout.with_object(replace(new, yaw=item.yaw))
        return layout

    # ---- success
    def describe_failure(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> str:
        opening = index.drawer_opening(data, self.cabinet.name)
        if self.item is None:
            return f"the drawer is out {opening * 100:.1f} cm (needs {self.open_min * 100:.0f} cm)"
        inside = "in" if self._item_inside(data, index) else "not in"
        return f"the {self.item.description} is {inside} the drawer, which is out {opening * 100:.1f} cm"

    def success_body(self, index: SceneIndex) -> int:
        return index.body[self.drawer_body]

    def object_speed(self, data: mujoco.MjData, index: SceneIndex) -> float:
        v = abs(float(data.qvel[index.drawer_dof[self.cabinet.name]]))
        if self.item is not None:
            d = index.object_dof[self.item.name]
            v = max(v, float(np.linalg.norm(data.qvel[d : d + 3])))
        return v

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        opening = index.drawer_opening(data, self.cabinet.name)
        if self.item is None:
            return opening >= self.open_min
        return opening <= self.closed_max and self._item_inside(data, index)

    def _item_inside(self, data: mujoco.MjData, index: SceneIndex) -> bool:
        from .scene import cabinet_drawer_interior

        assert self.item is not None
        db = index.body[self.drawer_body]
        p = data.xmat[db].reshape(3, 3).T @ (data.xpos[index.body[self.item.name]] - data.xpos[db])
        (x0, x1), (y0, y1), (z0, z1) = cabinet_drawer_interior(index.layout.object(self.cabinet.name))
        return bool(x0 < p[0] < x1 and y0 < p[1] < y1 and z0 < p[2] < z1)

    # ---- expert
    def grasp_aim_index(self) -> int | None:
        return 2 if self.item is not None else None  # drawer_tidy: (handle, pull, item aim, inside)

    def expert_poses(self, poses: dict[str, np.ndarray]) -> tuple:
        """(handle pose, pull[, item aim, inside pose]) for DrawerExpert.plan, from SimRobot.object_poses()."""
        from .scene import cabinet_drawer_interior, cabinet_handle_point

        spec = self.cabinet
        drawer = pose_matrix(poses[self.drawer_body])
        handle = drawer.copy()
        handle[:3, 3] = drawer[:3, :3] @ np.array(cabinet_handle_point(spec)) + drawer[:3, 3]
        if self.item is None:
            return handle, self.pull
        (x0, _), _, (z0, _) = cabinet_drawer_interior(spec)
        # the middle of the part of the drawer that comes out from under the top (drawer frame, closed)
        inside = drawer.copy()
        inside[:3, 3] = drawer[:3, :3] @ np.array([(x0 - spec.size[0] + self.pull) / 2, 0.0, z0]) + drawer[:3, 3]
        return handle, self.pull, pose_matrix(poses[self.item.name]), inside

    def make_expert(self, kin=None, rate_hz: float = 15.0):
        from .drawer_expert import DrawerExpert
        from .expert import ExpertConfig

        name = self.item.description if self.item is not None else ""
        cfg = ExpertConfig(rate_hz=rate_hz, object_name=name, target_name=self.cabinet.description)
        if self.item is not None:
            # 20 cm above the item and above its lift: a cabinet raised 10 cm has its drawer's top
            # edge 19 cm above the table, and the moves at 12 / 15 cm swept the arm into it
            cfg = replace(cfg, pregrasp_height=0.2, lift_height=0.2)
        return DrawerExpert(kin, cfg)


_INSTRUCTION = "put the red cube into the bowl"
_PARAPHRASES = (
    "place the red block in the bowl",
    "pick up the red cube and drop it into the bowl",
    "move the red cube so that it ends up inside the bowl",
    "could you put the red box into the bowl",
    "grab the crimson cube and set it in the bowl",
)

_TRAINING_PARAPHRASES = (
    "please put the red cube into the bowl",
    "put the red cube in the bowl",
    "lift the red cube and put it into the bowl",
    "take the red cube and put it in the bowl",
    "transfer the red cube to the bowl",
    "deposit the red cube into the bowl",
    "carry the red cube over to the bowl",
    "the red cube goes into the bowl",
    "i want the red cube in the bowl",
    "get the red cube into the bowl",
    "put the scarlet cube into the bowl",
    "put the red square into the bowl",
    "put the red cube into the dish",
    "put the red cube into the basin",
    "now put the red cube into the bowl please",
    "stick the red cube in the bowl",
    "bring the red cube to the bowl",
    "load the red cube into the bowl",
    "toss the red cube into the bowl",
    "fetch the red cube and put it into the bowl",
)

# written for the test range, never used to choose or tune anything
_TEST_WORDINGS = (
    "would you kindly relocate the red cube into the bowl",
    "position the red cube within the bowl",
    "shift the red cube into the bowl",
    "the red cube belongs in the bowl",
)


def _cube_to_bowl(name: str, arm: ArmChoice = "auto") -> PickPlaceTask:
    return PickPlaceTask(
        name=name,
        moved=RED_CUBE,
        target=BOWL,
        instruction=_INSTRUCTION,
        paraphrases=_PARAPHRASES,
        training_paraphrases=_TRAINING_PARAPHRASES,
        test_wordings=_TEST_WORDINGS,
        arm=arm,
    )


# stack_bowls (issue 27): a small bowl into a large one, like the paper's "stack the bowls". The
# small bowl's 6.8 cm rim fits the gripper's 10 cm opening: it is pinched across its walls.
RED_BOWL = ObjectSpec(
    name="red_bowl",
    kind="bowl",
    description="red bowl",
    size=(0.028, 0.03, 0.006),
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.78, 0.16, 0.14, 1.0),
    mass=0.08,
)
WHITE_BOWL = replace(BOWL, name="white_bowl", description="white bowl")

_STACK_PARAPHRASES = (
    "place the red bowl inside the white bowl",
    "stack the red bowl in the white bowl",
    "nest the red bowl in the white one",
    "pick up the red bowl and set it down in the white bowl",
    "could you drop the red bowl into the white bowl",
)
_STACK_TRAINING = (
    "please put the red bowl into the white bowl",
    "put the red bowl in the white bowl",
    "lift the red bowl and put it into the white bowl",
    "take the red bowl and put it in the white bowl",
    "transfer the red bowl to the white bowl",
    "the red bowl goes into the white bowl",
    "i want the red bowl in the white bowl",
    "get the red bowl into the white bowl",
    "put the scarlet bowl into the white bowl",
    "put the red bowl into the pale bowl",
    "bring the red bowl to the white bowl",
    "load the red bowl into the white bowl",
)
_STACK_TEST = (
    "would you kindly relocate the red bowl into the white bowl",
    "position the red bowl within the white bowl",
    "shift the red bowl into the white bowl",
    "the red bowl belongs in the white bowl",
)

# fruit_into_basket (issue 27): a fruit-like object into a rectangular basket.
APPLE = ObjectSpec(
    name="apple",
    kind="sphere",
    description="apple",
    size=(0.027,),
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.7, 0.08, 0.12, 1.0),
    mass=0.07,
)
BASKET = ObjectSpec(
    name="basket",
    kind="basket",
    description="basket",
    size=(0.06, 0.047, 0.045, 0.006),
    pos=(0.0, 0.0, 0.0),
    yaw=0.0,
    rgba=(0.3, 0.35, 0.42, 1.0),
    mass=0.3,
)

_FRUIT_PARAPHRASES = (
    "place the apple in the basket",
    "pick up the apple and drop it into the basket",
    "move the apple so that it ends up inside the basket",
    "could you put the red fruit into the basket",
    "grab the apple and set it in the basket",
)
_FRUIT_TRAINING = (
    "please put the apple into the basket",
    "put the apple in the basket",
    "lift the apple and put it into the basket",
    "take the apple and put it in the basket",
    "transfer the apple to the basket",
    "deposit the apple into the basket",
    "carry the apple over to the basket",
    "the apple goes into the basket",
    "i want the apple in the basket",
    "get the apple into the basket",
    "put the apple into the hamper",
    "bring the apple to the basket",
    "load the apple into the basket",
)
_FRUIT_TEST = (
    "would you kindly relocate the apple into the basket",
    "position the apple within the basket",
    "shift the apple into the basket",
    "the apple belongs in the basket",
)

# open_drawer and drawer_tidy (issue 27): an articulated drawer; drawer_tidy is the long-horizon
# task (open, pick, place, close) whose instruction alone does not say which stage the robot is in.
_DRAWER_PARAPHRASES = (
    "pull the drawer open",
    "slide the drawer out",
    "could you open up the drawer",
    "drag the drawer out towards you",
    "yank the drawer open",
)
_DRAWER_TRAINING = (
    "please open the drawer",
    "open the drawer now",
    "open this drawer",
    "open the drawer please",
    "draw the drawer open",
    "i want the drawer open",
    "the drawer should be open",
    "open the cabinet drawer",
    "extend the drawer",
    "open the drawer fully",
    "go and open the drawer",
    "have the drawer open",
)
_DRAWER_TEST = (
    "would you kindly open the drawer",
    "make sure the drawer is open",
    "leave the drawer open",
    "the drawer needs opening",
)
_TIDY_PARAPHRASES = (
    "pull the drawer out, drop the red cube inside and push it shut",
    "could you open the drawer, place the red block in it and shut it",
    "store the red cube in the drawer and close the drawer again",
    "slide the drawer open, set the red cube in it, then slide it closed",
    "put away the red cube in the drawer, opening and closing it",
)
_TIDY_TRAINING = (
    "please open the drawer, put the red cube into it and close it",
    "open the drawer, put the red cube in it and close it",
    "open the drawer, put the red cube into it, close it",
    "first open the drawer, put the red cube into it and close it",
    "open the drawer, put the scarlet cube into it and close it",
    "open the drawer, lay the red cube into it and close it",
    "open the drawer, put the red square into it and close it",
    "open the drawer, load the red cube into it and close it",
    "open the drawer, stow the red cube into it and close it",
    "open the drawer, insert the red cube and close it",
    "open the drawer, put the red cube into it and close it afterwards",
)
_TIDY_TEST = (
    "would you kindly open the drawer, put the red cube into it and close it",
    "tidy the red cube into the drawer",
    "open the drawer, put the red cube into it and finally close it",
)

# hang_cup (issue 27): a mug hung by its handle on a mug tree's peg (sim/hang_cup.py)
_HANG_PARAPHRASES = (
    "put the mug on the peg of the mug tree",
    "hook the mug onto the mug tree",
    "could you hang up the cup on the stand",
    "pick up the mug and hang it by its handle on the peg",
    "slide the mug's handle over the peg",
)
_HANG_TRAINING = (
    "please hang the mug on the mug tree",
    "hang the mug on the mug tree now",
    "lift the mug and hang it on the mug tree",
    "take the mug and hang it on the mug tree",
    "the mug goes on the mug tree",
    "i want the mug on the mug tree",
    "hang the blue mug on the mug tree",
    "hang the mug on the rack",
    "hang the mug on the holder",
    "get the mug hung on the mug tree",
    "place the mug so it hangs on the mug tree",
)
_HANG_TEST = (
    "would you kindly hang the mug on the mug tree",
    "the mug belongs on the mug tree",
    "leave the mug hanging on the mug tree",
)

TASKS: dict[str, Task] = {
    "cube_to_bowl": _cube_to_bowl("cube_to_bowl"),
    "cube_to_bowl_left": _cube_to_bowl("cube_to_bowl_left", "left"),
    "cube_to_bowl_right": _cube_to_bowl("cube_to_bowl_right", "right"),
    "stack_bowls": PickPlaceTask(
        name="stack_bowls",
        instruction="put the red bowl into the white bowl",
        paraphrases=_STACK_PARAPHRASES,
        training_paraphrases=_STACK_TRAINING,
        test_wordings=_STACK_TEST,
        moved=RED_BOWL,
        target=WHITE_BOWL,
        moved_yaw=(-math.pi, math.pi),
        # the red bowl's origin may sit anywhere its rim fits: 6.5 - 3.4 cm from the centre, + 1 mm
        inside_margin=0.032,
        moved_upright=True,
        grasp_height=0.02,  # pads at two thirds of its 3 cm walls
    ),
    "open_drawer": DrawerTask(
        name="open_drawer",
        instruction="open the drawer",
        paraphrases=_DRAWER_PARAPHRASES,
        training_paraphrases=_DRAWER_TRAINING,
        test_wordings=_DRAWER_TEST,
    ),
    "drawer_tidy": DrawerTask(
        name="drawer_tidy",
        instruction="open the drawer, put the red cube into it and close it",
        paraphrases=_TIDY_PARAPHRASES,
        training_paraphrases=_TIDY_TRAINING,
        test_wordings=_TIDY_TEST,
        item=RED_CUBE,
        cabinet_y=(0.1, 0.26),  # room for the cube on its outer side, within the arm's 0.48 m
        max_episode_s=50.0,  # its expert takes 28-31 s
    ),
    "fruit_into_basket": PickPlaceTask(
        name="fruit_into_basket",
        instruction="put the apple into the basket",
        paraphrases=_FRUIT_PARAPHRASES,
        training_paraphrases=_FRUIT_TRAINING,
        test_wordings=_FRUIT_TEST,
        moved=APPLE,
        target=BASKET,
        moved_yaw=(-math.pi, math.pi),
        target_yaw=(-0.4, 0.4),
        inside_margin=0.022,  # the apple's centre 5 mm past where its side would touch a wall
        # 7.5 cm between the pads: 1 cm clear of the apple each side, and clear of the basket's 9.4 cm
        # wide walls (a full 10 cm opening pushed the fingers into them and the retreat dragged the
        # apple along the bottom)
        release_opening=75.0,
    ),
    "hang_cup": HangCupTask(
        name="hang_cup",
        instruction="hang the mug on the mug tree",
        paraphrases=_HANG_PARAPHRASES,
        training_paraphrases=_HANG_TRAINING,
        test_wordings=_HANG_TEST,
    ),
}


def get_task(name: str) -> Task:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown sim task {name!r}; choose one of {sorted(TASKS)}") from None


def make_layout(task: str, seed: int, perturbation: str = "none") -> TaskLayout:
    """The layout of one episode. Deterministic in (task, seed, perturbation)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    t = get_task(task)
    p = get_perturbation(perturbation)
    nominal = t.sample(np.random.default_rng([int(seed), 0]), int(seed))
    return p.apply(nominal, t, np.random.default_rng([int(seed), 1]))
