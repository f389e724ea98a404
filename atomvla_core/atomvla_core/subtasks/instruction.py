"""Rule-based reading of common high-level instruction forms into canonical atomic steps.

    "put the red cube into the bowl"                 -> Pick up the red cube, Place the red cube into the bowl
    "pick up the white mug and place it on the left plate" -> same shape
    "pick up the apple", "open the drawer", "push the box to the left", "move the arm to the bowl"
Clauses joined by "and"/"then"/"," are read in order; "it" refers to the last object named.
"""

from __future__ import annotations

import re

from atomvla_core.subtasks.vocabulary import (
    CLOSE,
    MOVE,
    OPEN,
    PICK,
    PLACE,
    PRONOUNS,
    PUSH,
    Step,
    normalize_text,
    place_prep,
    strip_article,
)


class InstructionParseError(ValueError):
    """No rule-based template matches the instruction."""


_CLAUSE_VERBS = (
    r"put|place|move|drop|set|transfer|bring|insert|stack|pick|grasp|grab|lift|take|open|close|shut|push|reach|go"
)
_SPLIT = re.compile(rf"\s*(?:,\s*and then|,\s*then|\band then|\bthen|;|\.|,\s*and|,|\band)\s+(?=(?:{_CLAUSE_VERBS})\b)")
_NOUN = r"(?P<obj>[a-z0-9][a-z0-9 \-']*?)"
_TGT = r"(?P<tgt>[a-z0-9][a-z0-9 \-']*?)"
_UNSUPPORTED_RELATIONS = r"next to|in front of|behind|beside|near|to the left of|to the right of|under|below|above"

_CLAUSES: tuple[tuple[str, re.Pattern], ...] = tuple(
    (kind, re.compile(rx))
    for kind, rx in (
        ("relation", rf"^(?:put|place|move|set|bring|drop) {_NOUN} (?P<rel>{_UNSUPPORTED_RELATIONS}) {_TGT}$"),
        ("move", rf"^(?:move|bring) (?:the )?(?:(?:left|right) )?(?:arm|gripper|hand) (?:to|towards|toward) {_NOUN}$"),
        (
            "pick_place",
            rf"^(?:put|place|move|drop|set|transfer|bring|insert|stack) {_NOUN} "
            rf"(?P<prep>into|inside of|inside|in|on top of|onto|on|to) {_TGT}$",
        ),
        ("pick", rf"^(?:pick up|grasp|grab|lift up|lift|take|pick) {_NOUN}(?: up)?$"),
        ("move", rf"^(?:reach for|reach|go to|approach) {_NOUN}$"),
        ("open", rf"^open {_NOUN}$"),
        ("close", rf"^(?:close|shut) {_NOUN}$"),
        ("push", rf"^push {_NOUN}(?: (?:to|towards|toward|into|onto|forward|back|away|left|right|across)\b.*)?$"),
    )
)


def _clauses(instruction: str) -> list[str]:
    text = normalize_text(instruction)
    text = re.sub(r"^(?:please|can you|could you)\s+", "", text)
    return [c.strip(" ,") for c in _SPLIT.split(text) if c.strip(" ,")]


def instruction_steps(instruction: str) -> list[Step]:
    """Canonical steps of a common instruction form. Raises InstructionParseError otherwise."""
    steps: list[Step] = []
    last_obj: str | None = None
    opened: str | None = None  # "open the drawer, put the cube into it and close it": it = the drawer

    def noun(phrase: str, closing: bool = False) -> str:
        p = strip_article(phrase.strip())
        if p in PRONOUNS:
            if closing and opened is not None:
                return opened
            if last_obj is None:
                raise InstructionParseError(f"'{phrase}' in '{instruction}' refers to nothing named before it")
            return last_obj
        if not p:
            raise InstructionParseError(f"a clause of '{instruction}' names no object")
        return p

    clauses = _clauses(instruction)
    if not clauses:
        raise InstructionParseError("the instruction is empty")
    for clause in clauses:
        for kind, rx in _CLAUSES:  # noqa: B007 -- `kind` of the matching clause is read after the loop
            m = rx.match(clause)
            if m:
                break
        else:
            raise InstructionParseError(
                f"no template for '{clause}' (forms: put X into/on Y, pick up X [and place it on Y], "
                "open/close/push X, move the arm to X)"
            )
        g = m.groupdict()
        if kind == "relation":
            raise InstructionParseError(
                f"'{clause}': the relation '{g['rel']}' cannot be said with Place into/on; write a plan file"
            )
        if kind == "pick_place":
            obj = noun(g["obj"])
            tgt = noun(g["tgt"])
            if not (steps and steps[-1] == Step(PICK, obj)):
                steps.append(Step(PICK, obj))
            steps.append(Step(PLACE, obj, tgt, place_prep(g["prep"]) if g["prep"] != "to" else "on"))
            last_obj = obj
            continue
        obj = noun(g["obj"], closing=kind == "close")
        if kind == "open":
            opened = obj
        if kind == "move":
            steps.append(Step(MOVE, f"the {obj}"))
        else:
            steps.append(Step({"pick": PICK, "open": OPEN, "close": CLOSE, "push": PUSH}[kind], obj))
        last_obj = obj
    return steps
