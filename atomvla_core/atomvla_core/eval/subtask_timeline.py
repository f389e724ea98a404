"""Subtask timelines of a recording: annotated (the `<bag>.subtasks.json` sidecar) and what the
subtask monitor's logic (SubtaskProgressTracker) would have said, replayed at the frame rate.

The tracker is fed what subtask_monitor_node feeds it: time, the measured gripper positions and
joint velocities (here finite differences of the measured state at the frame rate, an
approximation of the node's feedback-rate signal).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from atomvla_core.robot import LEFT_GRIPPER, RIGHT_GRIPPER
from atomvla_core.robot.kinematics import R1LiteKinematics
from atomvla_core.subtasks.annotate import sidecar_path
from atomvla_core.subtasks.plan import PlanError, SubtaskPlan, make_plan
from atomvla_core.subtasks.progress import ProgressConfig, SubtaskProgressTracker, hand_positions
from atomvla_core.subtasks.schema import Subtask


@dataclass
class SubtaskTimeline:
    """Per-frame subtask index (-1 = none) and the instruction of each index."""

    source: str  # "annotation:<file>", "monitor:<plan source>"
    steps: tuple[str, ...]
    index: np.ndarray  # (T,) int
    events: list[dict] = field(default_factory=list)  # monitor advances: {"time_s", "from", "reason"}

    def instruction_at(self, frame: int) -> str:
        i = int(self.index[frame])
        return self.steps[i] if 0 <= i < len(self.steps) else ""

    def to_dict(self) -> dict:
        spans = []
        for i, step in enumerate(self.steps):
            frames = np.flatnonzero(self.index == i)
            if frames.size:
                spans.append({"instruction": step, "start_frame": int(frames[0]), "end_frame": int(frames[-1])})
        return {"source": self.source, "spans": spans, "events": self.events}


def load_annotation(bag: str | Path, num_frames: int, fps: float) -> tuple[list[Subtask] | None, str | None]:
    """(subtasks in this extraction's frames, note) or (None, why not); (None, None) without a sidecar.

    A sidecar written at another fps is mapped by time; one that does not fit the episode is
    reported, not used.
    """
    p = sidecar_path(bag)
    if not p.is_file():
        return None, None
    try:
        doc = json.loads(p.read_text())
        subs = [Subtask.from_json(d) for d in doc["tasks"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"{p.name}: unreadable subtask sidecar ({e}); subtask timeline without annotation"
    src_fps = float(doc.get("fps") or fps)
    if abs(src_fps - fps) > 1e-6:
        k = fps / src_fps
        subs = [
            Subtask(s.instruction, int(round(s.start_frame * k)), int(round((s.end_frame + 1) * k)) - 1) for s in subs
        ]
    note = None
    subs = [s for s in subs if s.start_frame < num_frames]
    if subs and subs[-1].end_frame != num_frames - 1:
        # A truncated bag ends early (or the sidecar's frames end a frame off): fit the last span.
        note = (
            f"{p.name} covers {subs[-1].end_frame + 1} frames, the recording has {num_frames}: "
            "last annotated subtask cut/extended to the end"
        )
        subs[-1] = Subtask(subs[-1].instruction, subs[-1].start_frame, num_frames - 1)
    problems = _layout_problems(subs, num_frames)
    if problems:
        return None, f"{p.name} does not fit this episode ({num_frames} frames at {fps:g} fps): {'; '.join(problems)}"
    return subs, note


def _layout_problems(subs: list[Subtask], num_frames: int) -> list[str]:
    """Only the frame layout matters here (the wording was checked when it was annotated)."""
    if not subs:
        return ["no subtask inside the episode"]
    out = []
    if subs[0].start_frame != 0:
        out.append(f"first subtask starts at frame {subs[0].start_frame}, not 0")
    for i, (a, b) in enumerate(
        zip(subs, subs[1:], strict=False), 1
    ):  # strict=False: pairwise (the [1:] side is one shorter)
        if b.start_frame != a.end_frame + 1:
            out.append(f"subtasks {i} and {i + 1} are not contiguous ({a.end_frame} -> {b.start_frame})")
    if any(s.start_frame > s.end_frame for s in subs):
        out.append("a subtask starts after it ends")
    return out


def annotated_timeline(subtasks: list[Subtask], num_frames: int, source: str) -> SubtaskTimeline:
    index = np.full(num_frames, -1, dtype=np.int64)
    for i, s in enumerate(subtasks):
        index[s.start_frame : min(s.end_frame, num_frames - 1) + 1] = i
    return SubtaskTimeline(source, tuple(s.instruction for s in subtasks), index)


def monitor_plan(
    instruction: str,
    plan_file: str | Path | None,
    annotated: list[Subtask] | None,
    known_plans: Sequence[Sequence[str]] | None = None,
) -> tuple[SubtaskPlan | None, str | None]:
    """The plan the monitor would run: plan file / templates / the trained plan the instruction
    names (as the node), else the annotated steps."""
    try:
        return make_plan(instruction, plan_file=plan_file, known_plans=known_plans), None
    except PlanError as e:
        if annotated:
            return SubtaskPlan(instruction, tuple(s.instruction for s in annotated), "annotation"), (
                f"no runtime plan for '{instruction}' ({e}); the monitor replay uses the annotated steps"
            )
        return None, f"no subtask plan for '{instruction}' ({e}): no monitor timeline, the policy gets no subtask"


def monitor_timeline(
    plan: SubtaskPlan, times_s: np.ndarray, state: np.ndarray, config: ProgressConfig = ProgressConfig()
) -> SubtaskTimeline:
    """Replay SubtaskProgressTracker over the recording; index[k] = the subtask it publishes at frame k."""
    times_s = np.asarray(times_s, float)
    T = len(times_s)
    vel = np.zeros_like(state, dtype=float)
    if T > 1:
        vel[1:] = np.diff(state, axis=0) / np.diff(times_s)[:, None]
    t0 = float(times_s[0]) if T else 0.0
    tracker = SubtaskProgressTracker(plan, t0, config)
    kin = R1LiteKinematics()  # hand positions, as the node computes them from the arm feedback
    index = np.zeros(T, dtype=np.int64)
    for k in range(T):
        st = tracker.update(
            float(times_s[k]),
            grippers=(float(state[k, LEFT_GRIPPER]), float(state[k, RIGHT_GRIPPER])),
            joint_velocities=vel[k],
            hand_positions=hand_positions(kin, state[k]),
        )
        index[k] = st.index
    events = [{"time_s": float(t - t0), "from": int(i), "reason": r} for t, i, r in tracker.history]
    return SubtaskTimeline(f"monitor:{plan.source}", plan.steps, index, events)
