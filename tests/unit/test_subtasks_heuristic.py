"""Heuristic annotator on synthetic scripted-like episodes: boundary error vs ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from atomvla_core.data.episode import Episode
from atomvla_core.robot.spec import arm_slice, gripper_index
from atomvla_core.subtasks.heuristic import (
    HeuristicAnnotationError,
    HeuristicAnnotator,
    HeuristicConfig,
    boundary_errors,
    gripper_events,
)
from atomvla_core.subtasks.schema import Subtask
from atomvla_core.subtasks.validate import check_invariants

FPS = 30.0
# Stated bound: interior boundaries within 2 frames (67 ms at 30 fps) in the median, 5 at worst.
MEDIAN_BOUND_FRAMES = 2
MAX_BOUND_FRAMES = 5


def _min_jerk(q0: np.ndarray, q1: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n, endpoint=False)[1:] if n > 1 else np.ones(1)
    s = np.append(s, 1.0)[:n]
    w = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q0 + (q1 - q0) * w[:, None]


def synthetic_episode(
    rng: np.random.Generator,
    instruction: str = "put the red cube into the bowl",
    n_objects: int = 1,
    side: str = "right",
    noise: bool = True,
    gripper_commands: bool = True,
    idle_s: float | None = None,
    command_noise: float = 0.0,
) -> tuple[Episode, list[int]]:
    """A scripted pick-and-place: approach, descend, close (arm still), lift, carry, lower, open
    (arm still), retreat. Ground truth: Pick up ends on the last still frame of the grasp, Place on
    the last still frame of the release; the final step runs to the end."""
    d = lambda lo, hi: max(2, int(round(rng.uniform(lo, hi) * FPS)))  # noqa: E731
    q = rng.uniform(-0.3, 0.3, 6)
    arm: list[np.ndarray] = [np.repeat(q[None], d(0.2, 0.8) if idle_s is None else max(1, int(idle_s * FPS)), 0)]
    cmd_g: list[np.ndarray] = [np.full(len(arm[0]), 100.0)]
    gt: list[int] = []
    obj_level = []

    def seg(q1, n, g):
        nonlocal q
        arm.append(_min_jerk(q, q1, n))
        cmd_g.append(np.full(n, g))
        q = q1

    def dwell(n, g):
        arm.append(np.repeat(q[None], n, 0))
        cmd_g.append(np.full(n, g))

    for k in range(n_objects):
        pre = rng.uniform(-0.8, 0.8, 6)
        seg(pre, d(1.0, 1.8), 100.0)
        seg(pre + rng.uniform(-0.15, 0.15, 6), d(0.4, 0.7), 100.0)
        dwell(d(0.4, 0.7), 0.0)
        gt.append(sum(len(a) for a in arm) - 1)
        obj_level.append(rng.uniform(35, 65))
        seg(q + rng.uniform(-0.2, 0.2, 6), d(0.4, 0.7), 0.0)
        seg(rng.uniform(-0.8, 0.8, 6), d(0.8, 1.6), 0.0)
        seg(q + rng.uniform(-0.15, 0.15, 6), d(0.4, 0.7), 0.0)
        dwell(d(0.3, 0.6), 100.0)
        gt.append(sum(len(a) for a in arm) - 1)
        seg(q + rng.uniform(-0.3, 0.3, 6), d(0.5, 0.9), 100.0)
    seg(rng.uniform(-0.3, 0.3, 6), d(0.6, 1.2), 100.0)
    arm_cmd = np.concatenate(arm)
    g_cmd = np.concatenate(cmd_g)
    T = len(arm_cmd)
    # Measured gripper: first-order lag, stopped by the held object; measured arm lags one frame.
    g_state = np.empty(T)
    g_state[0] = 100.0
    grasp_no = -1
    for t in range(1, T):
        if g_cmd[t] < 50 and g_cmd[t - 1] >= 50:
            grasp_no += 1
        target = max(g_cmd[t], obj_level[grasp_no]) if g_cmd[t] < 50 else g_cmd[t]
        g_state[t] = g_state[t - 1] + 0.3 * (target - g_state[t - 1])
    arm_state = np.concatenate([arm_cmd[:1], arm_cmd[:-1]])
    if noise:
        arm_state = arm_state + rng.normal(0, 0.002, arm_state.shape)
        g_state = g_state + rng.normal(0, 1.0, T)
    state = np.zeros((T, 14))
    action = np.zeros((T, 14))
    other = "left" if side == "right" else "right"
    state[:, arm_slice(side)] = arm_state
    action[:, arm_slice(side)] = arm_cmd + (rng.normal(0, command_noise, arm_cmd.shape) if command_noise else 0.0)
    state[:, gripper_index(side)] = g_state
    action[:, gripper_index(side)] = g_cmd if gripper_commands else 100.0
    state[:, gripper_index(other)] = 100.0 + (rng.normal(0, 0.5, T) if noise else 0)
    action[:, gripper_index(other)] = 100.0
    ep = Episode(instruction, FPS, np.arange(T) / FPS, state, action)
    return ep, gt[:-1]  # the last Place ends at T-1 by definition


def _boundary_errors(n_eps: int, seed: int, **kw) -> np.ndarray:
    rng = np.random.default_rng(seed)
    errs = []
    ann = HeuristicAnnotator()
    for _ in range(n_eps):
        ep, gt = synthetic_episode(rng, side=str(rng.choice(["left", "right"])), **kw)
        res = ann.annotate(ep)
        assert check_invariants(res.subtasks, len(ep), ep.instruction) == []
        truth = [Subtask(s.instruction, 0, g) for s, g in zip(res.subtasks, gt + [len(ep) - 1], strict=True)]
        errs += list(boundary_errors(res.subtasks, truth))  # raises if the counts differ
    return np.asarray(errs)


def test_pick_place_boundaries_match_ground_truth() -> None:
    errs = _boundary_errors(20, seed=0)
    print(f"heuristic boundary error (1 object, 20 eps): median {np.median(errs):.1f} frames, max {errs.max()}")
    assert np.median(errs) <= MEDIAN_BOUND_FRAMES
    assert errs.max() <= MAX_BOUND_FRAMES


def test_two_object_sequence_boundaries() -> None:
    errs = _boundary_errors(
        10, seed=1, instruction="put the red cube into the bowl, then put the blue cube on the plate", n_objects=2
    )
    print(f"heuristic boundary error (2 objects, 10 eps): median {np.median(errs):.1f} frames, max {errs.max()}")
    assert len(errs) == 30
    assert np.median(errs) <= MEDIAN_BOUND_FRAMES
    assert errs.max() <= MAX_BOUND_FRAMES


def test_teleop_like_noisy_commands() -> None:
    errs = _boundary_errors(10, seed=11, command_noise=0.003)
    print(f"heuristic boundary error (noisy commands, 10 eps): median {np.median(errs):.1f} frames, max {errs.max()}")
    assert np.median(errs) <= MEDIAN_BOUND_FRAMES
    assert errs.max() <= MAX_BOUND_FRAMES


def test_measured_gripper_used_when_commands_are_flat() -> None:
    errs = _boundary_errors(10, seed=2, gripper_commands=False)
    assert np.median(errs) <= MEDIAN_BOUND_FRAMES


def test_names_come_from_the_instruction() -> None:
    ep, _ = synthetic_episode(
        np.random.default_rng(3), instruction="Pick up the white mug and place it on the left plate."
    )
    res = HeuristicAnnotator().annotate(ep)
    assert [s.instruction for s in res.subtasks] == ["Pick up the white mug", "Place the white mug on the left plate"]
    assert (
        res.annotator == "heuristic" and res.subtasks[0].start_frame == 0 and res.subtasks[-1].end_frame == len(ep) - 1
    )


def test_no_gripper_event_is_a_clear_error() -> None:
    ep, _ = synthetic_episode(np.random.default_rng(4))
    ep.action[:, [6, 13]] = 100.0
    ep.state[:, [6, 13]] = 100.0
    with pytest.raises(HeuristicAnnotationError, match=r"needs 1 grasp but 0 gripper close events"):
        HeuristicAnnotator().annotate(ep)


def test_single_step_instruction_is_a_clear_error() -> None:
    ep, _ = synthetic_episode(np.random.default_rng(5), instruction="pick up the apple")
    with pytest.raises(HeuristicAnnotationError, match="single atomic step"):
        HeuristicAnnotator().annotate(ep)


def test_unknown_instruction_form_is_a_clear_error() -> None:
    ep, _ = synthetic_episode(np.random.default_rng(6), instruction="wave at the camera")
    with pytest.raises(HeuristicAnnotationError, match="instruction not understood"):
        HeuristicAnnotator().annotate(ep)


def _push_episode(rng: np.random.Generator, pause: bool) -> tuple[Episode, int]:
    q0 = rng.uniform(-0.3, 0.3, 6)
    q1 = q0 + rng.uniform(-0.6, 0.6, 6)
    q2 = q1 + rng.uniform(-0.4, 0.4, 6)
    parts = [np.repeat(q0[None], 10, 0), _min_jerk(q0, q1, 45)]
    if pause:
        parts.append(np.repeat(q1[None], 12, 0))
    gt = sum(len(p) for p in parts) - 1
    parts += [_min_jerk(q1, q2, 40), np.repeat(q2[None], 10, 0)]
    arm = np.concatenate(parts)
    T = len(arm)
    state = np.zeros((T, 14))
    state[:, 0:6] = arm + rng.normal(0, 0.002, arm.shape)
    state[:, [6, 13]] = 100.0
    action = state.copy()
    action[:, 0:6] = arm
    return Episode("push the box to the left", FPS, np.arange(T) / FPS, state, action), gt


def test_push_without_gripper_event_splits_at_the_contact_pause() -> None:
    ep, gt = _push_episode(np.random.default_rng(7), pause=True)
    res = HeuristicAnnotator().annotate(ep)
    assert [s.instruction for s in res.subtasks] == ["Move arm to the box", "Push the box"]
    assert abs(res.subtasks[0].end_frame - gt) <= MAX_BOUND_FRAMES


def test_push_without_any_pause_is_a_clear_error() -> None:
    ep, _ = _push_episode(np.random.default_rng(8), pause=False)
    ep.state[:, 0:6] = ep.action[:, 0:6] = np.linspace(0, 2, len(ep))[:, None] * np.ones(6)  # one steady motion
    with pytest.raises(HeuristicAnnotationError, match="no gripper event and no pause"):
        HeuristicAnnotator().annotate(ep)


def test_gripper_events_hysteresis_ignores_noise_and_blips() -> None:
    rng = np.random.default_rng(9)
    g = np.r_[np.full(50, 100.0), np.full(60, 45.0), np.full(50, 100.0)] + rng.normal(0, 3.0, 160)
    g[20] = 30.0  # one-frame sensor blip while open
    assert gripper_events(g) == [(50, "close"), (110, "open")]
    assert gripper_events(np.full(100, 100.0) + rng.normal(0, 3.0, 100)) == []
    assert gripper_events(g, HeuristicConfig(debounce_frames=1))[0] == (20, "close")


def test_short_regrasp_blip_is_not_a_grasp() -> None:
    ep, gt = synthetic_episode(np.random.default_rng(10), noise=False)
    g = ep.action[:, 13].copy()
    g[3:8] = 0.0  # a 5-frame twitch of the trigger before the approach
    ep.action[:, 13] = g
    res = HeuristicAnnotator().annotate(ep)
    assert len(res.subtasks) == 2 and abs(res.subtasks[0].end_frame - gt[0]) <= MAX_BOUND_FRAMES
