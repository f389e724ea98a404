"""MuJoCo stand-in for the R1 Lite: task scenes, success checks, perturbations, rendering.

    from atomvla_core.sim import SimRobot, SimConfig
    sim = SimRobot(SimConfig())
    obs = sim.reset("cube_to_bowl", seed=0, perturbation="none")   # -> Observation
    obs = sim.step(q14_targets)                                      # JOINT_NAMES order, grippers 0..100

Importing this package imports mujoco; set MUJOCO_GL=egl first on a headless machine.
The scripted expert (expert.py) and the shim logic (shim.py) are imported from their modules.
"""

from .layout import ObjectSpec, Platform, Region, TableConfig, TaskLayout, Workspace
from .perturbations import PERTURBATIONS, Perturbation, get_perturbation
from .rendering import CameraConfig, RenderConfig, SceneRenderer
from .scene import CAMERA_NAMES, SceneIndex, build_scene_spec, compile_scene
from .sim_robot import Observation, SimConfig, SimRobot, default_torso_position
from .success import SuccessConfig, SuccessMonitor
from .tasks import TASKS, Task, get_task, make_layout

__all__ = [
    "CAMERA_NAMES",
    "PERTURBATIONS",
    "TASKS",
    "CameraConfig",
    "ObjectSpec",
    "Observation",
    "Perturbation",
    "Platform",
    "Region",
    "RenderConfig",
    "SceneIndex",
    "SceneRenderer",
    "SimConfig",
    "SimRobot",
    "SuccessConfig",
    "SuccessMonitor",
    "TableConfig",
    "Task",
    "TaskLayout",
    "Workspace",
    "build_scene_spec",
    "compile_scene",
    "default_torso_position",
    "get_perturbation",
    "get_task",
    "make_layout",
]
