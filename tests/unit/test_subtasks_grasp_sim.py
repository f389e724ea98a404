"""Grasp detection against MuJoCo ground truth: the scripted expert's real grasps are detected after
they happen, and closes beside or above the cube (the expert aimed off it) are never called a grasp."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.sim import RenderConfig, SimConfig, SimRobot
from atomvla_core.sim.grasp_truth import expert_grasp_trace
from atomvla_core.subtasks.plan import SubtaskPlan
from atomvla_core.subtasks.progress import GraspDetector, ProgressConfig, SubtaskProgressTracker

PICK_PLACE = SubtaskPlan(
    "put the red cube into the bowl", ("Pick up the red cube", "Place the red cube into the bowl"), "template"
)
CFG = ProgressConfig(subtask_timeout_s=None)


@pytest.fixture(scope="module")
def rig():
    sim = SimRobot(SimConfig(render=RenderConfig(cameras={})))
    yield sim, R1LiteKinematics()
    sim.close()


def _feed(trace):
    """(first detector "object" time, tracker Pick -> Place advance time and reason)."""
    det = GraspDetector(CFG)
    tr = SubtaskProgressTracker(PICK_PLACE, float(trace.time[0]), CFG)
    t_det = t_adv = None
    reason = ""
    for t, g, v, gt in zip(trace.time, trace.gripper, trace.joint_velocity, trace.task_gripper, strict=True):
        det.update(float(t), float(gt))
        if t_det is None and det.grasp(float(t))[0] == "object":
            t_det = float(t)
        st = tr.update(float(t), grippers=(float(g[0]), float(g[1])), joint_velocities=v)
        if t_adv is None and st.index >= 1:
            t_adv, reason = float(t), st.last_advance_reason
    return t_det, t_adv, reason


@pytest.mark.parametrize("seed", [0, 2])
def test_expert_grasp_is_detected_after_it_happens(rig, seed):
    sim, kin = rig
    trace = expert_grasp_trace(seed, sim=sim, kin=kin)
    gt = trace.grasp_time
    assert gt is not None and trace.success, "the expert should grasp, lift and place the cube"
    t_det, t_adv, reason = _feed(trace)
    assert t_det is not None and gt + CFG.grasp_hold_s - 0.05 <= t_det <= gt + 1.0, (
        gt,
        t_det,
    )  # stops within the band ~20 ms before contact
    lift = float(trace.time[np.argmax(trace.held & trace.lifted)])
    assert t_det < lift + 0.5, "detected around the lift, before the transport is under way"
    # the tracker waits out the lift: its Pick -> Place switch lands where the demos' labels switch
    assert t_adv == pytest.approx(t_det + CFG.pick_lift_s, abs=0.02) and "object in hand, lifted" in reason
    assert abs(t_adv - trace.pick_end_time) < 0.25, (t_adv, trace.pick_end_time)


@pytest.mark.parametrize(
    "seed,offset,smooth",
    [
        (502, (0.0, 0.0, 0.10), True),  # closes in the air above the cube
        (2, (0.0, 0.04, 0.0), True),  # beside it
        (3, (0.0, 0.05, 0.0), False),  # a finger lands on the cube, shoves it, then snaps shut
    ],
)
def test_a_close_on_nothing_is_never_a_grasp(rig, seed, offset, smooth):
    sim, kin = rig
    trace = expert_grasp_trace(seed, grasp_offset=offset, sim=sim, kin=kin)
    assert trace.grasp_time is None and not trace.held.any(), "ground truth: the pads never pinch the cube"
    g, t = trace.task_gripper, trace.time
    k85 = int(np.argmax(g < 85.0))
    k_old = int(np.searchsorted(t, t[k85] + 0.5))
    if smooth:  # the old bug: 0.5 s after going below 85 an empty gripper still closing reads 5..85
        assert 5.0 <= g[k_old] < 85.0, "the old rule would have said 'object in hand' here"
    assert g[k_old : k_old + 100].min() < 1.0, "closed on nothing, the pads meet (reads ~0)"
    t_det, t_adv, _ = _feed(trace)
    assert t_det is None and t_adv is None
