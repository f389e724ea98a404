"""Scripted-expert rollouts with per-sample grasp ground truth, to calibrate grasp detection.

    tr = expert_grasp_trace(seed=0)                          # the expert's real pick-and-place
    tr = expert_grasp_trace(seed=3, grasp_offset=(0.04, 0, 0))  # the plan aims 4 cm off: closes on air
    tr.time, tr.gripper, tr.held, tr.lifted                  # (T,) arrays at `sample_hz` (sim time)

The expert is driven like `atomvla sim collect` (one target per frame at its 15 Hz, the sim's
tracker slewing between them, the last target held `settle_s`), and sampled at the joint-feedback
rate the subtask monitor sees (100 Hz). Ground truth from the physics, never from the gripper value:
  held   both finger pads of the task arm are in contact with the object,
  lifted the object's centre is > `lift_min` above where it rests on the table.
A real grasp = held while lifted at some sample; its time = the start of that contact run.
`grasp_offset` shifts the object pose the expert plans on (not the object), so the fingers close
beside or above it: a failed grasp with a plausible motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from atomvla_core.robot import gripper_index


@dataclass(frozen=True)
class GraspTrace:
    seed: int
    side: str
    grasp_offset: tuple[float, float, float]
    time: np.ndarray  # (T,) sim s
    gripper: np.ndarray  # (T, 2) measured left, right (0..100), what the monitor is fed
    joint_velocity: np.ndarray  # (T, 14)
    held: np.ndarray  # (T,) bool, both pads touch the object
    lifted: np.ndarray  # (T,) bool
    close_time: float  # when the expert's close phase starts (s)
    pick_end_time: float  # end of the expert's lift = where the demos' labels switch Pick -> Place (s)
    success: bool  # the sim's (dwelled) task success at the end

    @property
    def task_gripper(self) -> np.ndarray:
        return self.gripper[:, 0 if self.side == "left" else 1]

    @property
    def grasp_time(self) -> float | None:
        """Start of the first contact run of both pads that reaches a lift; None: no real grasp."""
        both = self.held & self.lifted
        if not both.any():
            return None
        k = int(np.argmax(both))
        while k > 0 and self.held[k - 1]:
            k -= 1
        return float(self.time[k])


def expert_grasp_trace(
    seed: int,
    grasp_offset=(0.0, 0.0, 0.0),
    task: str = "cube_to_bowl",
    sample_hz: float = 100.0,
    settle_s: float = 1.0,
    lift_min: float = 0.01,
    sim=None,
    kin=None,
) -> GraspTrace:
    """One episode (see the module docstring). Pass `sim` / `kin` to reuse them over episodes.
    Raises atomvla_core.sim.expert.PlanningError if the (offset) plan is unreachable."""
    from atomvla_core.robot.kinematics import R1LiteKinematics
    from atomvla_core.sim import RenderConfig, SimConfig, SimRobot
    from atomvla_core.sim.collect import _steps_at
    from atomvla_core.sim.expert import PickPlaceExpert
    from atomvla_core.sim.tasks import PickPlaceTask

    sim = sim or SimRobot(SimConfig(render=RenderConfig(cameras={})))
    kin = kin or R1LiteKinematics()
    obs = sim.reset(task, seed, render=False)
    lay, t = sim.layout, sim.task
    if not isinstance(t, PickPlaceTask):
        raise ValueError(f"{task}: grasp traces follow a pick-and-place task's object")
    side = lay.arm
    poses = sim.object_poses()
    aim, target = t.expert_poses(poses)
    aim[:3, 3] += np.asarray(grasp_offset, dtype=float)
    ecfg = t.expert_config()
    plan = PickPlaceExpert(kin, ecfg).plan(obs.joint_position, side, aim, target, torso=sim.torso_position())
    m, d, ix = sim.model, sim.data, sim.index
    obj = ix.body[t.moved_object]
    pads = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_gripper_finger_link{i}_pad") for i in (1, 2)]
    if min(pads) < 0:
        raise ValueError(f"robot MJCF has no {side}_gripper_finger_link1_pad / _link2_pad geoms")
    z_rest = float(poses[t.moved_object][2])
    dt = m.opt.timestep
    n_frames = len(plan.targets) + int(round(settle_s * ecfg.rate_hz))
    frame_step, sample_step = _steps_at(ecfg.rate_hz, dt), _steps_at(sample_hz, dt)
    end = frame_step(n_frames - 1)
    rows_t, rows_g, rows_v, rows_h, rows_l = [], [], [], [], []
    step = k = j = 0
    while step <= end:
        while k < n_frames and frame_step(k) <= step:
            sim.set_targets(plan.targets[min(k, len(plan.targets) - 1)])
            k += 1
        nxt = min(sample_step(j), frame_step(k) if k < n_frames else end + 1)
        if nxt > step:
            sim.advance(int(nxt - step))
            step = int(nxt)
        if sample_step(j) == step:
            q = sim.joint_position()
            g = d.contact.geom[: d.ncon]
            gb = m.geom_bodyid[g] if len(g) else np.zeros((0, 2), int)
            touch = [
                bool(np.any(((g[:, 0] == p) & (gb[:, 1] == obj)) | ((g[:, 1] == p) & (gb[:, 0] == obj)))) for p in pads
            ]
            rows_t.append(sim.time)
            rows_g.append((q[gripper_index("left")], q[gripper_index("right")]))
            rows_v.append(sim.joint_velocity())
            rows_h.append(touch[0] and touch[1])
            rows_l.append(float(d.xpos[obj][2]) > z_rest + lift_min)
            j += 1
    return GraspTrace(
        seed=seed,
        side=side,
        grasp_offset=tuple(float(x) for x in grasp_offset),
        time=np.asarray(rows_t),
        gripper=np.asarray(rows_g, float),
        joint_velocity=np.asarray(rows_v),
        held=np.asarray(rows_h),
        lifted=np.asarray(rows_l),
        close_time=plan.phase("close").start_frame * plan.dt,
        pick_end_time=(plan.phase("lift").end_frame + 1) * plan.dt,
        success=sim.is_success(),
    )


__all__ = ["GraspTrace", "expert_grasp_trace"]
