"""The base of every sim task (what a layout, an expert and a success check read of a task) and the
pose convention the experts plan on. sim/tasks.py holds the registry and the tasks themselves."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from .layout import ObjectSpec, TaskLayout, Workspace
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
    max_episode_s: float = 30.0  # an evaluation episode's default length (sim s), with room past the expert's plan

    def sample(self, rng: np.random.Generator, seed: int) -> TaskLayout:
        raise NotImplementedError

    @property
    def prototypes(self) -> tuple[ObjectSpec, ...]:
        """The task's own objects (before placement)."""
        raise NotImplementedError

    def make_expert(self, kin=None, rate_hz: float = 15.0):
        """The task's scripted expert: `.plan(q, side, *expert_poses(poses), torso=...)` -> ExpertPlan."""
        raise NotImplementedError

    def expert_poses(self, poses: dict[str, np.ndarray]) -> tuple:
        """What the expert's plan takes after (q, side), from SimRobot.object_poses()."""
        raise NotImplementedError

    def grasp_aim_index(self) -> int | None:
        """Which of expert_poses() is a grasp aim that collect's grasp jitter may move (None: none)."""
        return None

    def in_target(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        """Geometry only: the moved object is where the task wants it (ignores contacts, motion)."""
        raise NotImplementedError

    def is_success(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> bool:
        """The instantaneous predicate: in the target and no robot geom touching the moved object.
        The episode outcome is dwelled on top of it (sim/success.py, SimRobot.is_success)."""
        return self.in_target(model, data, index) and not index.robot_touches(data, self.success_body(index))

    def describe_failure(self, model: mujoco.MjModel, data: mujoco.MjData, index: SceneIndex) -> str:
        """Why an episode that ended now failed, in a user's words (collect's and expert-check's notes)."""
        lay = index.layout
        obj, tgt = lay.object(self.moved_object), lay.object(self.target_object)
        where = np.round(data.xpos[index.body[obj.name]], 3).tolist()
        return f"the {obj.description} did not end up in the {tgt.description} (final position {where})"

    def success_body(self, index: SceneIndex) -> int:
        """The body the robot must have let go of (no robot geom touching it) for success."""
        return index.body[self.moved_object]

    def object_speed(self, data: mujoco.MjData, index: SceneIndex) -> float:
        """Speed (m/s) of what must come to rest for success: the moved object's linear speed."""
        v = index.object_dof[self.moved_object]
        return float(np.linalg.norm(data.qvel[v : v + 3]))  # free joint: world-frame linear velocity first


def pose_matrix(pose7: np.ndarray) -> np.ndarray:
    """[x y z qw qx qy qz] (SimRobot.object_poses) -> 4x4 homogeneous transform (what the expert plans on)."""
    w, x, y, z = (float(v) for v in pose7[3:7] / np.linalg.norm(pose7[3:7]))
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = pose7[:3]
    return T
