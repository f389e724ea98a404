"""Atomic subtask annotations: one episode is covered by 2-5 contiguous subtasks (method.md)."""

from __future__ import annotations

from dataclasses import dataclass

MIN_SUBTASKS = 2
MAX_SUBTASKS = 5


@dataclass(frozen=True)
class Subtask:
    """One atomic subtask over frames start_frame..end_frame (both inclusive)."""

    instruction: str
    start_frame: int
    end_frame: int

    def to_json(self) -> dict:
        return {"instruction": self.instruction, "start_frame": self.start_frame, "end_frame": self.end_frame}

    @classmethod
    def from_json(cls, d: dict) -> "Subtask":
        return cls(str(d["instruction"]), int(d["start_frame"]), int(d["end_frame"]))


class AnnotationError(Exception):
    """An episode could not be annotated; `reason` says why in one line (shown in summaries)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class SubtaskValidationError(AnnotationError, ValueError):
    """A segmentation breaks a rule of method.md and no unambiguous repair exists.

    `index` is the 1-based position of the offending subtask in the answer, when there is one.
    """

    def __init__(self, reason: str, index: int | None = None) -> None:
        super().__init__(reason)
        self.index = index


class SubtaskParseError(SubtaskValidationError):
    """The annotator's answer is not the expected JSON ({"tasks": [...]})."""


def tasks_to_json(subtasks: "list[Subtask] | tuple[Subtask, ...]") -> list[dict]:
    return [s.to_json() for s in subtasks]


@dataclass(frozen=True)
class Annotation:
    """A validated segmentation of one episode and where it came from (the sidecar's content)."""

    subtasks: tuple[Subtask, ...]
    annotator: str  # "heuristic" | "llm"
    model: str | None = None
    repairs: tuple[str, ...] = ()
    cached: bool = False

    def to_sidecar(self, **extra: object) -> dict:
        return {
            "tasks": tasks_to_json(self.subtasks),
            "annotator": self.annotator,
            "model": self.model,
            "repairs": list(self.repairs),
            **extra,
        }
