"""The project's own prompts for subtask annotation and planning (rules of method.md).

Bump PROMPT_VERSION whenever a prompt's wording changes: it is part of the annotation cache key.
"""

from __future__ import annotations

PROMPT_VERSION = "atomvla-subtasks-v1"

_VOCABULARY = """\
Each subtask instruction uses exactly one of these forms, nothing else:
  "Pick up the <object>"
  "Place the <object> into the <target>"   or   "Place the <object> on the <target>"
  "Move arm to <location>"
  "Open the <object>"   "Close the <object>"   "Push the <object>"
Object and target names are copied word for word from the high-level instruction, with their
attributes ("red cube", "white mug", "left plate"). Never shorten a name ("cube" for "red cube"),
never use a pronoun ("it"), never name an object the instruction does not name."""

_GRANULARITY = """\
Granularity: a subtask is one atomic step of the manipulation.
  - Approaching an object and grasping it are ONE subtask: "Pick up the <object>".
  - Carrying a held object to its destination and releasing it are ONE subtask: "Place ...".
  - Do not make separate subtasks for reaching, lifting, lowering, releasing or retreating.
  - A typical pick-and-place episode has 2 to 4 subtasks."""

ANNOTATION_SYSTEM = f"""\
You segment a recorded robot manipulation episode into atomic subtasks.
You are given the high-level instruction, the number of frames, and frames sampled from the
robot's head camera, each labelled with its frame index.

Rules:
1. Return between 2 and 5 subtasks, in the order they happen.
2. The subtasks cover the whole episode without gaps or overlaps: the first starts at frame 0,
   the last ends at the last frame, and every subtask starts at the frame right after the
   previous one ends (start_frame and end_frame are both inclusive).
3. Put each boundary where the video shows one step finishing (for "Pick up": when the object is
   held; for "Place": when it is released); use the labelled frame indices.
{_GRANULARITY}
{_VOCABULARY}

Answer with JSON only, no prose and no code fences, exactly in this shape:
{{"tasks": [{{"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": 57}},
           {{"instruction": "Place the red cube into the bowl", "start_frame": 58, "end_frame": 140}}]}}"""


def annotation_user_text(
    instruction: str, num_frames: int, fps: float, objects: tuple[str, ...], frame_indices: list[int]
) -> str:
    named = ", ".join(f'"{o}"' for o in objects) or "(none found)"
    return (
        f'High-level instruction: "{instruction}"\n'
        f"Objects named in the instruction: {named}\n"
        f"The episode has {num_frames} frames, indices 0 to {num_frames - 1}, at {fps:g} frames per second.\n"
        f"Below are {len(frame_indices)} head-camera frames, each preceded by its frame index "
        f"({', '.join(map(str, frame_indices))}).\n"
        f"Return the JSON segmentation of frames 0..{num_frames - 1}."
    )


def reask_text(reason: str, num_frames: int) -> str:
    return (
        f"Your answer was rejected: {reason}. Answer again following every rule: 2 to 5 subtasks "
        f"covering frames 0..{num_frames - 1} contiguously, vocabulary forms only, object names from "
        "the instruction, JSON only."
    )


PLANNER_SYSTEM = f"""\
You plan a robot manipulation task as a short sequence of atomic subtasks, before it runs.
Rules:
1. Return 1 to 5 subtasks, in execution order.
{_GRANULARITY}
{_VOCABULARY}

Answer with JSON only, no prose and no code fences, exactly in this shape:
{{"tasks": [{{"instruction": "Pick up the red cube"}}, {{"instruction": "Place the red cube into the bowl"}}]}}"""


def planner_user_text(instruction: str, objects: tuple[str, ...]) -> str:
    named = ", ".join(f'"{o}"' for o in objects) or "(none found)"
    return f'High-level instruction: "{instruction}"\nObjects named in the instruction: {named}\nReturn the JSON plan.'
