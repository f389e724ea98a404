"""Task registry: what to put on the table for a seed, the instruction, and the success check.

`make_layout(task, seed, perturbation)` is the one entry point: it samples the nominal layout
from `seed` (the same for every perturbation, so a perturbed episode differs from its nominal
twin only by the perturbation) and then applies the perturbation with its own seeded stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import mujoco
import numpy as np

from atomvla_core.robot import Side

from .layout import ObjectSpec, TaskLayout, Workspace, far_enough
from .perturbations import get_perturbation
from .scene import SceneIndex

ArmChoice = Literal["auto", "left", "right"]


@dataclass(frozen=True)
class Task:
    """Base of every task. Subclasses implement `sample` and `in_target`."""

    name: str
    instruction: str
    paraphrases: tuple[str, ...]  # the paraphrase perturbation's wordings (evaluation only)
    arm: ArmChoice = "auto"
    moved_object: str = ""  # what the robot carries (a position shift moves it)
    target_object: str = ""  # where it goes (a height change raises it)
    workspace: Workspace = Workspace()
    # wordings the train_paraphrase variation draws from: none of `paraphrases`, none of their
    # distinctive words (tests/unit/test_sim_variations.py)
    training_paraphrases: tuple[str, ...] = ()
    # a user's own wordings for the test range (scripts/eval_generalisation.sh): in neither pool,
    # and no word of theirs beyond the task's instruction and function words is in either
    test_wordings: tuple[str, ...] = ()

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        raise NotImplementedError

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        """Geometry only: the moved object is where the task wants it (ignores contacts, motion)."""
        raise NotImplementedError

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        """The instantaneous predicate: in the target and no robot geom touching the moved object.
        The episode outcome is dwelled on top of it (sim/success.py, SimRobot.is_success)."""
        return self.in_target(model, data, index) and not index.robot_touches(data, index.body[self.moved_object])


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
class CubeToBowl(Task):
    """Put the red cube into the bowl. The arm is the side the cube is on (or fixed by `arm`);
    the bowl is placed within reach of the same arm.

    In target: the cube's centre is inside the bowl (horizontally within the inner radius less a
    margin, vertically between the bottom and the rim, in the bowl's frame) and the bowl is upright.
    `is_success` adds that no robot geom touches the cube; SimRobot's success further needs the
    cube at rest there, released, for SuccessConfig.dwell_s (sim/success.py).
    """

    moved_object: str = "red_cube"
    target_object: str = "bowl"
    min_gap: float = 0.05  # clear table between cube and bowl at reset
    inside_margin: float = 0.012

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        side: Side = self.arm if self.arm != "auto" else ("left" if rng.uniform() < 0.5 else "right")
        region = self.workspace.region(side)
        top = self.workspace.table.height
        cube_xy = region.sample(rng)
        cube = RED_CUBE.moved_to(cube_xy, top)
        cube = replace(cube, yaw=float(rng.uniform(-math.pi / 4, math.pi / 4)))
        for _ in range(200):
            bowl_xy = region.sample(rng)
            if far_enough(bowl_xy, BOWL.footprint_radius, [(cube_xy, cube.footprint_radius)], self.min_gap):
                break
        else:  # the regions are sized so this cannot happen; fail loudly if someone shrinks them
            raise RuntimeError(f"{self.name}: no bowl position {self.min_gap} m clear of the cube in {region}")
        bowl = BOWL.moved_to(bowl_xy, top)
        return TaskLayout(
            task=self.name,
            seed=seed,
            perturbation="none",
            arm=side,
            instruction=self.instruction,
            objects=(cube, bowl),
            workspace=self.workspace,
        )

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        cube_b = index.body[self.moved_object]
        bowl_b = index.body[self.target_object]
        inner_r, wall_h, _ = index.layout.object(self.target_object).size
        rot = data.xmat[bowl_b].reshape(3, 3)
        if rot[2, 2] < 0.9:  # bowl tipped over
            return False
        p = rot.T @ (data.xpos[cube_b] - data.xpos[bowl_b])
        if math.hypot(p[0], p[1]) > inner_r - self.inside_margin:
            return False
        return bool(0.0 < p[2] < wall_h)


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


def _cube_to_bowl(name: str, arm: ArmChoice = "auto") -> CubeToBowl:
    return CubeToBowl(
        name=name,
        instruction=_INSTRUCTION,
        paraphrases=_PARAPHRASES,
        training_paraphrases=_TRAINING_PARAPHRASES,
        test_wordings=_TEST_WORDINGS,
        arm=arm,
    )


TASKS: dict[str, Task] = {
    "cube_to_bowl": _cube_to_bowl("cube_to_bowl"),
    "cube_to_bowl_left": _cube_to_bowl("cube_to_bowl_left", "left"),
    "cube_to_bowl_right": _cube_to_bowl("cube_to_bowl_right", "right"),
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
