"""SimRobot: the R1 Lite in a task scene, driven by 14-D joint targets like the real robot.

    sim = SimRobot(SimConfig())
    obs = sim.reset("cube_to_bowl", seed=3, perturbation="height")
    obs = sim.step(q14_targets)        # control_decimation physics steps (500 Hz physics)

Targets are in the 14-D JOINT_NAMES order (arm radians, grippers 0..100). Like the vendor's
joint tracker, the position servos follow the target with the target itself slewed at the safe
velocity limits (joint_limits.yaml, `tracker_velocity_scale`), so a far target is approached at a
bounded speed rather than in one jump. The torso is held at its default pose.
A reset with the same (task, seed, perturbation) is bit-for-bit reproducible.

Success (Observation.success, is_success()) is dwelled: at 100 Hz of sim time the sim feeds a SuccessMonitor
(sim/success.py) with the task's instantaneous predicate (Task.is_success: in the target, no robot
contact; also Observation.in_target / in_target()), the object's speed and the task arm's measured
gripper, so only an object left at rest in the target, released, for SimConfig.success.dwell_s counts.
"""

from __future__ import annotations

import copy
import threading
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from atomvla_core.robot import (
    ACTION_DIM,
    SIDES,
    Side,
    arm_slice,
    finger_m_to_gripper,
    gripper_index,
    gripper_to_finger_m,
    home_position,
    load_joint_limits,
)

from atomvla_core.robot.spec import FINGER_STROKE_M, GRIPPER_OPEN

from .layout import TaskLayout
from .rendering import RenderConfig, SceneRenderer
from .scene import SceneIndex, build_scene_spec, compile_scene
from .success import SuccessConfig, SuccessMonitor
from .tasks import Task, get_task, make_layout


def default_torso_position() -> np.ndarray:
    """The table-top torso pose (atomvla_core.robot.torso.TORSO_DEFAULT), as a writable copy."""
    from atomvla_core.robot.torso import TORSO_DEFAULT

    return np.array(TORSO_DEFAULT, dtype=float)


@dataclass(frozen=True)
class SimConfig:
    robot_mjcf: str | Path | None = None  # None: robot_description.MJCF_PATH
    timestep: float = 0.002  # 500 Hz physics
    control_decimation: int = 10  # physics steps per step(): 50 Hz control
    render: RenderConfig = field(default_factory=RenderConfig)
    torso_position: tuple[float, float, float] | None = None  # None: default_torso_position()
    tracker_velocity_scale: float = 1.0  # x joint_limits max_velocity; 0 = no slew limit
    settle_steps: int = 100  # physics steps at reset so objects come to rest before t = 0
    success: SuccessConfig = field(default_factory=SuccessConfig)  # dwell, rest speed, released gripper
    success_check_every: int = 5  # physics steps between success samples (100 Hz: a 0.5 s dwell = 50 samples)

    def __post_init__(self) -> None:
        if not (0 < self.timestep <= 0.01):
            raise ValueError(f"timestep {self.timestep} s: use 0 < timestep <= 0.01")
        if self.control_decimation < 1:
            raise ValueError(f"control_decimation must be >= 1, got {self.control_decimation}")
        if self.success_check_every < 1:
            raise ValueError(f"success_check_every must be >= 1 physics step, got {self.success_check_every}")
        if self.tracker_velocity_scale < 0:
            raise ValueError("tracker_velocity_scale must be >= 0 (0 disables the slew limit)")


@dataclass(frozen=True)
class Observation:
    time: float  # sim seconds since reset
    joint_position: np.ndarray  # (14,) JOINT_NAMES order, grippers 0..100
    joint_velocity: np.ndarray  # (14,) rad/s, grippers units/s
    torso_position: np.ndarray  # (3,) torso_joint1..3
    images: dict[str, np.ndarray]  # head / wrist_left / wrist_right -> (H, W, 3) uint8, if rendered
    object_poses: dict[str, np.ndarray]  # name -> (7,) [x y z qw qx qy qz], world = base_link
    success: bool  # dwelled: at rest in the target, released, for SimConfig.success.dwell_s
    instruction: str
    task: str
    in_target: bool = False  # instantaneous Task.is_success (in the target, no robot contact)


class SimRobot:
    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()
        self._limits = load_joint_limits()
        self._vmax = self._limits.max_velocity * self.config.tracker_velocity_scale
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.index: SceneIndex | None = None
        self.layout: TaskLayout | None = None
        self.task: Task | None = None
        self._renderer: SceneRenderer | None = None
        self._target = np.zeros(ACTION_DIM)
        self._ctrl = np.zeros(ACTION_DIM)
        self._steps = 0
        self._success = SuccessMonitor(self.config.success)

    # ---- episode
    def reset(
        self, task: str = "cube_to_bowl", seed: int = 0, perturbation: str = "none", render: bool = True
    ) -> Observation:
        self.task = get_task(task)
        self.layout = make_layout(task, seed, perturbation)
        spec = build_scene_spec(self.layout, self.config.robot_mjcf, self.config.timestep)
        self.model = compile_scene(spec)
        self.data = mujoco.MjData(self.model)
        self.index = SceneIndex.build(self.model, self.layout)
        m, d, ix = self.model, self.data, self.index
        torso = np.asarray(
            self.config.torso_position if self.config.torso_position is not None else default_torso_position()
        )
        q0 = home_position()
        d.qpos[ix.torso_qpos] = torso
        for side in SIDES:
            d.qpos[ix.arm_qpos[side]] = q0[arm_slice(side)]
        self._set_fingers(q0)
        d.ctrl[ix.torso_actuators] = torso
        self._target = q0.copy()
        self._ctrl = q0.copy()
        d.ctrl[ix.actuators14] = self._ctrl
        mujoco.mj_forward(m, d)
        for _ in range(self.config.settle_steps):
            mujoco.mj_step(m, d)
        d.time = 0.0
        self._steps = 0
        self._success.reset()
        self._update_success()
        return self.observe(render=render)

    def _set_fingers(self, q14: np.ndarray) -> None:
        m, d, ix = self.model, self.data, self.index
        for side in SIDES:
            travel = float(gripper_to_finger_m(q14[gripper_index(side)]))
            d.qpos[ix.finger_qpos[side]] = travel
            j2 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{side}_gripper_finger_joint2")
            if j2 >= 0:  # the second finger mirrors the first (negative travel)
                d.qpos[m.jnt_qposadr[j2]] = -travel

    # ---- commands
    def set_targets(self, q14: np.ndarray) -> None:
        """14-D targets (JOINT_NAMES order). Values beyond the joint limits are clipped to them;
        the shim node refuses such commands before they get here."""
        q = np.asarray(q14, dtype=float)
        if q.shape != (ACTION_DIM,):
            raise ValueError(f"expected 14 joint targets in JOINT_NAMES order, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint targets must be finite, got {q}")
        self._target = self._limits.clip(q)

    def set_arm_target(self, side: Side, q6: np.ndarray) -> None:
        t = self._target.copy()
        t[arm_slice(side)] = q6
        self.set_targets(t)

    def set_gripper_target(self, side: Side, g: float) -> None:
        t = self._target.copy()
        t[gripper_index(side)] = g
        self.set_targets(t)

    @property
    def targets(self) -> np.ndarray:
        return self._target.copy()

    def advance(self, n_steps: int = 1) -> None:
        """Run `n_steps` physics steps towards the current targets."""
        self._require_reset()
        m, d, act = self.model, self.data, self.index.actuators14
        max_step = self._vmax * m.opt.timestep
        every = self.config.success_check_every
        limited = self.config.tracker_velocity_scale > 0
        ctrl, target, neg_step = self._ctrl, self._target, -max_step
        for i in range(1, n_steps + 1):
            if limited:
                ctrl += np.minimum(np.maximum(target - ctrl, neg_step), max_step)  # np.clip, without its wrapper
            else:
                ctrl[:] = target
            d.ctrl[act] = ctrl
            mujoco.mj_step(m, d)
            if (self._steps + i) % every == 0:  # on the physics clock, whatever the callers' chunking
                self._update_success()
        self._steps += n_steps

    def step(self, q14_targets: np.ndarray, render: bool = True) -> Observation:
        self.set_targets(q14_targets)
        self.advance(self.config.control_decimation)
        return self.observe(render=render)

    # ---- state
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def physics_steps(self) -> int:
        return self._steps

    @property
    def instruction(self) -> str:
        return self.layout.instruction

    def joint_position(self) -> np.ndarray:
        d, ix = self.data, self.index
        q = np.empty(ACTION_DIM)
        for side in SIDES:
            q[arm_slice(side)] = d.qpos[ix.arm_qpos[side]]
            q[gripper_index(side)] = finger_m_to_gripper(d.qpos[ix.finger_qpos[side]])
        return q

    def joint_velocity(self) -> np.ndarray:
        d, ix = self.data, self.index
        v = np.empty(ACTION_DIM)
        for side in SIDES:
            v[arm_slice(side)] = d.qvel[ix.arm_dof[side]]
            v[gripper_index(side)] = d.qvel[ix.finger_dof[side]] / FINGER_STROKE_M * GRIPPER_OPEN
        return v

    def joint_effort(self) -> np.ndarray:
        """Actuator forces (N m for arms; gripper actuator force) in JOINT_NAMES order."""
        return self.data.actuator_force[self.index.actuators14].copy()

    def torso_position(self) -> np.ndarray:
        return self.data.qpos[self.index.torso_qpos].copy()

    def torso_velocity(self) -> np.ndarray:
        return self.data.qvel[self.index.torso_dof].copy()

    def object_poses(self) -> dict[str, np.ndarray]:
        return self.index.object_poses(self.data)

    def is_success(self) -> bool:
        """Dwelled success (see the module docstring): the episode outcome."""
        return self._success.success

    def in_target(self) -> bool:
        """The task's instantaneous predicate now (in the target, no robot contact; not dwelled)."""
        return bool(self.task.is_success(self.model, self.data, self.index))

    @property
    def success_monitor(self) -> SuccessMonitor:
        return self._success

    def _update_success(self) -> None:
        m, d, ix, task, mon = self.model, self.data, self.index, self.task, self._success
        t = float(d.time)
        if not task.in_target(m, d, ix):
            mon.update(t, False, float("nan"), float("nan"), True)
            return
        speed = task.object_speed(d, ix)
        g = min(max(float(d.qpos[ix.finger_qpos[self.layout.arm]]) / FINGER_STROKE_M * GRIPPER_OPEN, 0.0), GRIPPER_OPEN)
        # the contact scan is the costly part: only needed when everything else holds
        touching = ix.robot_touches(d, task.success_body(ix)) if mon.condition(True, speed, g, False) else True
        mon.update(t, True, speed, g, touching)

    def qpos(self) -> np.ndarray:
        """A copy of the full physics qpos (what a renderer needs)."""
        return self.data.qpos.copy()

    def set_object_pose(self, name: str, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Teleport a free object (tests, scripted set-ups); its velocity is zeroed."""
        self._require_reset()
        if name not in self.index.object_qpos:
            raise KeyError(f"no free object {name!r}; objects: {list(self.index.object_qpos)}")
        a, v = self.index.object_qpos[name], self.index.object_dof[name]
        self.data.qpos[a : a + 3] = pos
        if quat is not None:
            self.data.qpos[a + 3 : a + 7] = np.asarray(quat) / np.linalg.norm(quat)
        self.data.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._success.reset()  # a teleport is not a rest: success is earned again from here
        self._update_success()

    def save_state(self) -> dict:
        """Everything a later restore_state needs to continue exactly from here (physics, the
        tracker's command and target, the success monitor): for executing several candidate action
        chunks from one state (study/reward_check.py)."""
        self._require_reset()
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        buf = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, buf, spec)
        return {
            "physics": buf,
            "target": self._target.copy(),
            "ctrl": self._ctrl.copy(),
            "steps": self._steps,
            "success": copy.deepcopy(self._success),
            "layout": self.layout,
        }

    def restore_state(self, state: dict) -> None:
        """Back to a save_state() of this episode's scene: the same reset (or a later reset to the same
        task, seed and perturbation, which compiles the same scene)."""
        self._require_reset()
        saved = state.get("layout")
        if saved is not self.layout and (saved is None or saved.to_dict() != self.layout.to_dict()):
            raise ValueError("restore_state: the state was saved in another layout (reset to another seed since)")
        mujoco.mj_setState(self.model, self.data, state["physics"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self._target, self._ctrl = state["target"].copy(), state["ctrl"].copy()
        self._steps = int(state["steps"])
        self._success = copy.deepcopy(state["success"])

    def grasp_position(self, side: str) -> np.ndarray:
        """World position of the <side>_grasp site (the grasp centre between the pads)."""
        self._require_reset()
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{side}_grasp_site")
        if i < 0:
            raise ValueError(f"robot MJCF has no site {side}_grasp_site")
        return self.data.site_xpos[i].copy()

    def set_drawer_opening(self, cabinet: str, opening: float) -> None:
        """Put a cabinet's drawer `opening` m out (tests, scripted set-ups); its velocity is zeroed."""
        self._require_reset()
        if cabinet not in self.index.drawer_qpos:
            raise KeyError(f"no cabinet {cabinet!r}; cabinets: {list(self.index.drawer_qpos)}")
        travel = self.layout.object(cabinet).size[3]
        if not 0.0 <= opening <= travel:
            raise ValueError(f"opening={opening}: the {cabinet} drawer slides 0..{travel} m")
        self.data.qpos[self.index.drawer_qpos[cabinet]] = -opening
        self.data.qvel[self.index.drawer_dof[cabinet]] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._success.reset()
        self._update_success()

    def render(self, cameras: list[str] | None = None) -> dict[str, np.ndarray]:
        """Camera images now (renderer made lazily, in the calling thread)."""
        self._require_reset()
        if self._renderer is None:
            self._renderer = SceneRenderer(self.model, self.config.render)
        elif self._renderer.thread != threading.get_ident():  # its GL context belongs to another thread
            self._renderer.close()
            self._renderer = SceneRenderer(self.model, self.config.render)
        elif self._renderer.model is not self.model:  # a reset recompiled the scene
            self._renderer.rebind(self.model)  # keeps the GL render context when the assets match
        return self._renderer.render(self.data.qpos, cameras)

    def observe(self, render: bool = True, cameras: list[str] | None = None) -> Observation:
        self._require_reset()
        return Observation(
            time=self.time,
            joint_position=self.joint_position(),
            joint_velocity=self.joint_velocity(),
            torso_position=self.torso_position(),
            images=self.render(cameras) if render else {},
            object_poses=self.object_poses(),
            success=self.is_success(),
            instruction=self.layout.instruction,
            task=self.layout.task,
            in_target=self.in_target(),
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _require_reset(self) -> None:
        if self.data is None:
            raise RuntimeError("SimRobot: call reset(task, seed, perturbation) first")


__all__ = ["Observation", "SimConfig", "SimRobot", "default_torso_position"]
