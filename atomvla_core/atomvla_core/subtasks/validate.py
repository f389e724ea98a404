"""Validation and unambiguous repair of a subtask segmentation (method.md "Atomic subtasks").

Invariants of a valid segmentation of an episode with T frames:
  * 2..5 subtasks, sorted, contiguous: first starts at 0, last ends at T-1, each starts at the
    frame after the previous one ends (frames inclusive), start <= end;
  * every instruction is in canonical vocabulary form (vocabulary.py) and names objects of the
    high-level instruction;
  * granularity: no two adjacent subtasks that method.md merges (identical steps; approach
    "Move arm to the X" + "Pick up the X"; move "Move arm to the T" + "Place ... the T").

Repairs are made only where exactly one fix is possible, and each is reported in words; anything
else raises SubtaskValidationError with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Mapping, Sequence

from atomvla_core.subtasks.answer_json import parse_tasks_answer
from atomvla_core.subtasks.instruction import InstructionParseError, instruction_steps
from atomvla_core.subtasks.schema import MAX_SUBTASKS, MIN_SUBTASKS, Subtask, SubtaskValidationError
from atomvla_core.subtasks.vocabulary import (
    MOVE,
    PICK,
    PLACE,
    PRONOUNS,
    Step,
    VocabularyError,
    object_mentions,
    parse_step,
)


@dataclass(frozen=True)
class ValidationConfig:
    """How far repairs may go. Defaults follow the brief: off-by-one boundaries only."""

    boundary_tolerance: int = 1  # |gap| or |overlap| in frames at a boundary that is fixed
    max_edge_gap_frac: float = 0.25  # uncovered head/tail (fraction of T) that is extended
    min_subtasks: int = MIN_SUBTASKS
    max_subtasks: int = MAX_SUBTASKS


@dataclass(frozen=True)
class ValidationResult:
    subtasks: tuple[Subtask, ...]
    repairs: tuple[str, ...] = ()

    @property
    def repaired(self) -> bool:
        return bool(self.repairs)


@dataclass
class _Item:
    step: Step
    start: int
    end: int
    srcs: list[int] = field(default_factory=list)  # 1-based positions in the answer

    @property
    def label(self) -> str:
        return "subtask " + "+".join(map(str, self.srcs))


def _int_field(value: Any, name: str, pos: int, notes: list[str]) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool):
        raise SubtaskValidationError(f"subtask {pos} {name} {value!r} is not a frame index", pos)
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        notes.append(f"subtask {pos} {name} '{value}' read as {int(value)}")
        return int(value)
    raise SubtaskValidationError(f"subtask {pos} {name} {value!r} is not an integer frame index", pos)


def _coerce(raw: Sequence[Mapping | Subtask], num_frames: int, notes: list[str]) -> list[tuple[str, int, int, int]]:
    rows: list[list] = []
    for pos, r in enumerate(raw, start=1):
        if isinstance(r, Subtask):
            r = r.to_json()
        if not isinstance(r, Mapping):
            raise SubtaskValidationError(f"subtask {pos} is {type(r).__name__}, not an object", pos)
        instr = r.get("instruction")
        if not isinstance(instr, str) or not instr.strip():
            raise SubtaskValidationError(f"subtask {pos} has no instruction text", pos)
        s = _int_field(r.get("start_frame"), "start_frame", pos, notes)
        e = _int_field(r.get("end_frame"), "end_frame", pos, notes)
        if s is None and e is None:
            raise SubtaskValidationError(f"subtask {pos} '{instr}' has neither start_frame nor end_frame", pos)
        rows.append([instr, s, e, pos])
    # A missing bound follows from the neighbour in answer order (coverage leaves one choice).
    for i, row in enumerate(rows):
        instr, s, e, pos = row
        if e is None:
            nxt = rows[i + 1][1] if i + 1 < len(rows) else num_frames
            if nxt is None:
                raise SubtaskValidationError(
                    f"subtask {pos} '{instr}' has no end_frame and the next has no start_frame", pos
                )
            row[2] = nxt - 1
            notes.append(f"subtask {pos} end_frame missing: set to {row[2]}")
        if s is None:
            prev = rows[i - 1][2] if i > 0 else -1
            row[1] = prev + 1
            notes.append(f"subtask {pos} start_frame missing: set to {row[1]}")
    return [tuple(r) for r in rows]


def _template_place(obj: str, instruction: str) -> Step | None:
    try:
        places = [s for s in instruction_steps(instruction) if s.verb == PLACE and s.obj == obj]
    except InstructionParseError:
        return None
    return places[0] if len(places) == 1 else None


def _prep_for_target(obj: str, target: str, instruction: str) -> str | None:
    try:
        preps = {s.prep for s in instruction_steps(instruction) if s.verb == PLACE and s.target == target}
    except InstructionParseError:
        return None
    return preps.pop() if len(preps) == 1 else None


def mergeable(a: Step, b: Step) -> str | None:
    """Why two adjacent steps are one atomic subtask by method.md's granularity rules (or None)."""
    if a == b:
        return "the same step twice"
    if a.verb == MOVE and b.verb == PICK and a.obj == f"the {b.obj}":
        return "approach + grasp is one 'Pick up'"
    if a.verb == MOVE and b.verb == PLACE and a.obj == f"the {b.target}":
        return "move + release is one 'Place'"
    return None


def _read_steps(rows, instruction: str, mentions: tuple[str, ...], notes: list[str]) -> list[_Item]:
    items: list[_Item] = []
    last_obj: str | None = None
    for _k, (instr, s, e, pos) in enumerate(rows):
        try:
            ps = parse_step(instr, mentions, instruction)
        except VocabularyError as err:
            msg = f"subtask {pos} {err}" if str(err).startswith("'") else f"subtask {pos} '{instr.strip()}': {err}"
            raise SubtaskValidationError(msg, pos) from None
        step = ps.step
        local = list(ps.notes)

        # the current iteration's values, bound now (B023): resolve() runs only in this iteration anyway
        def resolve(o: str, last_obj: str | None = last_obj, pos=pos, instr=instr, local=local) -> str:
            if o not in PRONOUNS:
                return o
            if last_obj is None:
                raise SubtaskValidationError(
                    f"subtask {pos} '{instr.strip()}' says '{o}' before any object was picked", pos
                )
            local.append(f"'{o}' -> '{last_obj}'")
            return last_obj

        if ps.kind in ("place_notarget", "release"):
            obj = resolve(ps.obj_phrase)
            prev = items[-1].step if items else None
            tmpl = _template_place(obj, instruction)
            if prev is not None and prev.verb == MOVE and prev.obj.startswith("the "):
                tgt = prev.obj[4:]
                prep = _prep_for_target(obj, tgt, instruction)
                if tgt in mentions and prep:
                    step = Step(PLACE, obj, tgt, prep)
            if step is None and tmpl is not None:
                step = tmpl
            if step is None:
                raise SubtaskValidationError(
                    f"subtask {pos} '{instr.strip()}' has no target and the instruction does not name a unique one", pos
                )
            local.append(f"target taken from the instruction: '{step.target}'")
        else:
            assert step is not None
            step = replace(step, obj=resolve(step.obj), target=resolve(step.target) if step.target else None)
        if step.verb in (PICK, PLACE):
            last_obj = step.obj
        if step.text() != instr or local:
            detail = f" ({'; '.join(local)})" if local else ""
            notes.append(f"subtask {pos} '{instr}' -> '{step.text()}'{detail}")
        items.append(_Item(step, s, e, [pos]))
    return items


def _merge(items: list[_Item], notes: list[str]) -> list[_Item]:
    i = 0
    while i + 1 < len(items):
        a, b = items[i], items[i + 1]
        why = mergeable(a.step, b.step)
        if why is None:
            i += 1
            continue
        merged = _Item(b.step, min(a.start, b.start), max(a.end, b.end), a.srcs + b.srcs)
        notes.append(f"{a.label} and {b.label} merged into '{b.step.text()}' ({why})")
        items[i : i + 2] = [merged]
        i = max(i - 1, 0)
    return items


def _frames(items: list[_Item], T: int, cfg: ValidationConfig, notes: list[str]) -> None:
    for it in items:
        if it.start > T - 1:
            raise SubtaskValidationError(
                f"{it.label} starts at frame {it.start} but the episode has only {T} frames (0..{T - 1})", it.srcs[0]
            )
        if it.end > T - 1:
            notes.append(f"{it.label} end_frame {it.end} clipped to the last frame {T - 1}")
            it.end = T - 1
    first, last = items[0], items[-1]
    edge = int(cfg.max_edge_gap_frac * T)
    if first.start > 0:
        if first.start > edge:
            raise SubtaskValidationError(
                f"frames 0..{first.start - 1} are not covered (more than {cfg.max_edge_gap_frac:.0%} of the episode)",
                first.srcs[0],
            )
        notes.append(f"{first.label} start {first.start} extended to frame 0")
        first.start = 0
    if last.end < T - 1:
        if T - 1 - last.end > edge:
            raise SubtaskValidationError(
                f"frames {last.end + 1}..{T - 1} are not covered (more than {cfg.max_edge_gap_frac:.0%} of the episode)",
                last.srcs[0],
            )
        notes.append(f"{last.label} end {last.end} extended to the last frame {T - 1}")
        last.end = T - 1
    for a, b in zip(items, items[1:], strict=False):  # strict=False: pairwise (the [1:] side is one shorter)
        d = b.start - a.end - 1  # 0: contiguous, > 0: gap, < 0: overlap
        if d == 0:
            continue
        what = f"gap of {d}" if d > 0 else f"overlap of {-d}"
        where = f"{a.label} (ends {a.end}) and {b.label} (starts {b.start})"
        if abs(d) > cfg.boundary_tolerance or b.start - 1 < a.start:
            raise SubtaskValidationError(f"{what} frame{'s' if abs(d) > 1 else ''} between {where}", b.srcs[0])
        notes.append(f"{what} frame between {where}: {a.label} now ends at {b.start - 1}")
        a.end = b.start - 1


def validate_subtasks(
    raw: Sequence[Mapping | Subtask],
    num_frames: int,
    instruction: str,
    *,
    repair: bool = True,
    config: ValidationConfig = ValidationConfig(),
) -> ValidationResult:
    """Check a segmentation against every invariant; repair it where unambiguous.

    With repair=False any needed repair is an error (the first one is the reason).
    """
    T = int(num_frames)
    if T < config.min_subtasks:
        raise SubtaskValidationError(f"an episode of {T} frames cannot hold {config.min_subtasks} subtasks")
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        raise SubtaskValidationError(f"expected a list of subtasks, got {type(raw).__name__}")
    if len(raw) == 0:
        raise SubtaskValidationError(f"no subtasks (method.md needs {config.min_subtasks}-{config.max_subtasks})")
    notes: list[str] = []
    mentions = object_mentions(instruction)
    rows = _coerce(raw, T, notes)
    for instr, s, e, pos in rows:
        if e < s:
            raise SubtaskValidationError(f"subtask {pos} '{instr}' ends (frame {e}) before it starts (frame {s})", pos)
        if e < 0:
            raise SubtaskValidationError(f"subtask {pos} '{instr}' ends at negative frame {e}", pos)
    fixed = []
    for instr, s, e, pos in rows:
        if s < 0:
            notes.append(f"subtask {pos} start_frame {s} clipped to 0")
            s = 0
        fixed.append((instr, s, e, pos))
    order = sorted(range(len(fixed)), key=lambda i: fixed[i][1])
    for a, b in zip(order, order[1:], strict=False):  # strict=False: pairwise (the [1:] side is one shorter)
        if fixed[a][1] == fixed[b][1]:
            raise SubtaskValidationError(
                f"subtasks {fixed[a][3]} and {fixed[b][3]} both start at frame {fixed[a][1]}: their order is ambiguous",
                fixed[b][3],
            )
    if order != list(range(len(fixed))):
        notes.append("subtasks reordered by start_frame")
    rows = [fixed[i] for i in order]
    items = _read_steps(rows, instruction, mentions, notes)
    items = _merge(items, notes)
    _frames(items, T, config, notes)
    n = len(items)
    if not config.min_subtasks <= n <= config.max_subtasks:
        after = " after merging" if n != len(raw) else ""
        raise SubtaskValidationError(
            f"{n} subtask{'s' if n != 1 else ''}{after}; method.md needs {config.min_subtasks}-{config.max_subtasks}"
        )
    if notes and not repair:
        raise SubtaskValidationError(f"needs repair: {notes[0]}")
    out = tuple(Subtask(it.step.text(), it.start, it.end) for it in items)
    problems = check_invariants(out, T, instruction, config)
    if problems:  # a repair produced something invalid: a bug here, never silently passed on
        raise AssertionError(f"repair left invariant violations: {problems}")
    return ValidationResult(out, tuple(notes))


def validate_answer(
    text: str, num_frames: int, instruction: str, *, repair: bool = True, config: ValidationConfig = ValidationConfig()
) -> ValidationResult:
    """Parse an LLM answer ({"tasks": [...]}, possibly fenced or with prose) and validate it."""
    return validate_subtasks(parse_tasks_answer(text), num_frames, instruction, repair=repair, config=config)


def check_invariants(
    subtasks: Iterable[Subtask], num_frames: int, instruction: str, config: ValidationConfig = ValidationConfig()
) -> list[str]:
    """Every violated invariant, in words (empty list: valid). Independent of the repair path."""
    subs = list(subtasks)
    T = int(num_frames)
    out: list[str] = []
    if not config.min_subtasks <= len(subs) <= config.max_subtasks:
        out.append(f"{len(subs)} subtasks, need {config.min_subtasks}-{config.max_subtasks}")
    if not subs:
        return out
    if subs[0].start_frame != 0:
        out.append(f"first subtask starts at {subs[0].start_frame}, not 0")
    if subs[-1].end_frame != T - 1:
        out.append(f"last subtask ends at {subs[-1].end_frame}, not {T - 1}")
    for i, s in enumerate(subs, 1):
        if not (isinstance(s.start_frame, int) and isinstance(s.end_frame, int)):
            out.append(f"subtask {i} frames are not integers")
        elif s.start_frame > s.end_frame:
            out.append(f"subtask {i} starts after it ends")
    for i, (a, b) in enumerate(
        zip(subs, subs[1:], strict=False), 1
    ):  # strict=False: pairwise (the [1:] side is one shorter)
        if b.start_frame != a.end_frame + 1:
            out.append(f"subtasks {i} and {i + 1} are not contiguous ({a.end_frame} -> {b.start_frame})")
    mentions = object_mentions(instruction)
    steps: list[Step | None] = []
    for i, s in enumerate(subs, 1):
        try:
            ps = parse_step(s.instruction, mentions, instruction)
        except VocabularyError as e:
            out.append(f"subtask {i}: {e}")
            steps.append(None)
            continue
        if (
            ps.step is None
            or ps.notes
            or ps.step.text() != s.instruction
            or ps.step.obj in PRONOUNS
            or ps.step.target in PRONOUNS
        ):
            out.append(f"subtask {i} '{s.instruction}' is not in canonical vocabulary form")
        steps.append(ps.step)
    for i, (sa, sb) in enumerate(
        zip(steps, steps[1:], strict=False), 1
    ):  # strict=False: pairwise (the [1:] side is one shorter)
        if sa is not None and sb is not None and (why := mergeable(sa, sb)):
            out.append(f"subtasks {i} and {i + 1} should be one ({why})")
    return out
