"""LIBERO's instructions as atomic subtasks (the heuristic annotator of the paper's appendix, for
LIBERO's templates), and the runtime tracker that says which one the robot is in.

"pick up the X and place it in the basket" -> ["pick up the X", "place the X in the basket"]: the
pronoun is resolved so each subtask reads on its own, as the paper's standardised vocabulary does.
An instruction of another shape is one subtask (itself). Pure Python: the LIBERO venv and the
main one import it.
"""

from __future__ import annotations

import re

import numpy as np

_PICK_PLACE = re.compile(
    r"^\s*pick (?:up )?(?P<obj>.+?) and (?P<verb>place|put) (?P<pron>it|them) (?P<rest>.+?)\s*\.?\s*$", re.I
)
_PICK_PLACE_NOUN = re.compile(
    r"^\s*pick (?:up )?(?P<obj>.+?) and (?P<verb>place|put) (?P<rest>(in|on|into|onto|inside|at|to) .+?)\s*\.?\s*$",
    re.I,
)

CLOSE = 0.0  # an OSC_POSE gripper command above this closes the fingers (+1 close, -1 open)
GRASP_STEPS = 8  # closing commands in a row after which the pick subtask counts as done


def _base_object(obj: str) -> str:
    # "the black bowl between the plate and the ramekin" -> "the black bowl" for the place step
    return re.split(r"\s+(?:between|next to|on|in|from|at|that is|which is)\s+", obj.strip(), maxsplit=1)[0]


def subtask_plan(instruction: str) -> list[str]:
    """The subtasks of one LIBERO instruction, in order (lower case, as LIBERO words them)."""
    text = " ".join(str(instruction).split()).lower()
    m = _PICK_PLACE.match(text) or _PICK_PLACE_NOUN.match(text)
    if not m:
        return [text]
    obj = m.group("obj")
    return [f"pick up {obj}", f"{m.group('verb')} {_base_object(obj)} {m.group('rest')}"]


class SubtaskTracker:
    """Which subtask of the plan the robot is in, from the gripper commands it has executed: the
    pick subtask ends once the gripper has been commanded closed for GRASP_STEPS steps in a row
    (the same event the demos' boundary marks: the lift after the grasp). It never goes back."""

    def __init__(self, instruction: str) -> None:
        self.plan = subtask_plan(instruction)
        self.index = 0
        self._closed_run = 0

    @property
    def current(self) -> str:
        return self.plan[self.index]

    def observe(self, action: np.ndarray) -> None:
        if self.index >= len(self.plan) - 1:
            return
        self._closed_run = self._closed_run + 1 if float(np.asarray(action)[-1]) > CLOSE else 0
        if self._closed_run >= GRASP_STEPS:
            self.index += 1
            self._closed_run = 0


def subtask_segments(instruction: str, actions: np.ndarray) -> list[dict]:
    """A demo's subtasks as [{instruction, start_frame, end_frame}] over its frames, with the boundary
    where SubtaskTracker moves on when it is fed the demo's actions: the runtime's own rule, so the
    policy is trained on the subtask it will be given."""
    actions = np.asarray(actions)
    n = len(actions)
    tracker = SubtaskTracker(instruction)
    starts = [0]
    for t, a in enumerate(actions):
        before = tracker.index
        tracker.observe(a)
        if tracker.index != before and t + 1 < n:
            starts.append(t + 1)  # frame t+1 is the first observed after the switch
    ends = [s - 1 for s in starts[1:]] + [n - 1]
    return [
        {"instruction": tracker.plan[i], "start_frame": s, "end_frame": e}
        for i, (s, e) in enumerate(zip(starts, ends, strict=True))
    ]
