"""A user's wording of a task, mapped onto a plan the policy was trained on (the local fallback of
the runtime planner when no language model is configured).

A policy only knows the subtask strings of its training data ("Pick up the red cube", "Place the
red cube into the bowl"); a plan read off an unfamiliar wording by the templates ("Pick up the red
cube so that it ends up", "Place the crimson cube into the bowl") gives it text it has never seen.
So with the trained plans known, `match_known_plan` picks the one whose objects the instruction
names, in words or in common synonyms (SYNONYMS: colours and everyday object nouns, written from
general English, not from any evaluation set), and refuses to guess when none or several fit.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from pathlib import Path

from .vocabulary import MOVE, PLACE, VocabularyError, object_mentions, parse_step

# Each group: words that name the same colour or the same kind of object in an instruction.
SYNONYMS: tuple[frozenset[str], ...] = tuple(
    frozenset(g.split())
    for g in (
        # colours
        "red crimson scarlet ruby cherry vermilion maroon",
        "blue navy azure cobalt sapphire",
        "green emerald lime olive",
        "yellow golden gold lemon amber",
        "white ivory cream",
        "black ebony",
        "orange tangerine",
        "purple violet lilac magenta",
        "pink rose",
        "brown tan chocolate",
        "grey gray silver",
        # objects
        "cube block box brick square dice cuboid",
        "bowl dish basin",
        "basket bin hamper",
        "cup mug",
        "plate platter saucer",
        "drawer",
        "towel cloth rag",
        "ball sphere",
        "bottle flask",
        "can tin",
        "peg hook",
    )
)
_GROUP_OF: dict[str, frozenset[str]] = {w: g for g in SYNONYMS for w in g}


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def singular(word: str) -> str:
    """English plural -> singular for object nouns: berries -> berry, boxes/dishes/glasses -> box/
    dish/glass, cubes -> cube; glass, bus, basis stay as they are."""
    w = word.lower()
    if len(w) > 4 and w.endswith("ies"):
        return w[:-3] + "y"
    if w.endswith(("sses", "xes", "zes", "ches", "shes")):
        return w[:-2]
    if w.endswith("s") and not w.endswith(("ss", "us", "is")) and len(w) > 3:
        return w[:-1]
    return w


def same_word(a: str, b: str) -> bool:
    """One word names what the other does: equal, a plural of it, or in one synonym group."""
    a, b = singular(a), singular(b)
    if a == b:
        return True
    ga = _GROUP_OF.get(a)
    return ga is not None and b in ga


def names(instruction: str, phrase: str) -> bool:
    """Does the instruction name the object `phrase` ("red cube"): every word of the phrase, or a
    synonym of it, among the instruction's words?"""
    words = _words(instruction)
    return all(any(same_word(p, w) for w in words) for p in _words(phrase))


def plan_objects(plan: Sequence[str]) -> tuple[str, ...]:
    """The object phrases a canonical plan's steps name, moved objects and targets, in order."""
    out: list[str] = []
    for text in plan:
        # a canonical step names its own objects: read it against the nouns it contains
        try:
            parsed = parse_step(text, object_mentions(text), text)
        except VocabularyError:
            continue
        step = parsed.step
        if step is None or step.verb == MOVE:  # a reach names a place ("the drawer handle"), not an object
            continue
        for o in (step.obj, step.target if step.verb == PLACE else None):
            name = o.removeprefix("the ") if o else ""
            if name and name not in out:
                out.append(name)
    return tuple(out)


class NoKnownPlan(ValueError):
    """The instruction fits none, or more than one, of the plans the policy knows."""


def match_known_plan(instruction: str, plans: Iterable[Sequence[str]]) -> tuple[str, ...]:
    """The known plan whose objects the instruction names; among several, the one naming the most
    objects (a pick-and-place over a pick of the same object). NoKnownPlan when none fits or the
    best are tied."""
    known = list(dict.fromkeys(tuple(p) for p in plans))
    if not known:
        raise NoKnownPlan("no trained plans are known")
    scored = []
    for plan in known:
        objs = plan_objects(plan)
        if objs and all(names(instruction, o) for o in objs):
            scored.append((len(objs), plan))
    if not scored:
        listing = "; ".join(" -> ".join(p) for p in known[:5])
        raise NoKnownPlan(f"'{instruction}' names the objects of none of the trained plans ({listing})")
    best = max(n for n, _ in scored)
    top = [p for n, p in scored if n == best]
    if len(top) > 1:
        raise NoKnownPlan(f"'{instruction}' fits {len(top)} trained plans equally: {[' -> '.join(p) for p in top]}")
    return top[0]


def plan_vocabulary(plans: Iterable[Sequence[str]]) -> frozenset[str]:
    """Every subtask string of the known plans."""
    return frozenset(s for p in plans for s in p)


def trained_plans(checkpoint: str | Path) -> tuple[tuple[str, ...], ...]:
    """The subtask plans a policy checkpoint records it was trained on (() when it records none)."""
    import json

    try:
        doc = json.loads((Path(checkpoint) / "config.json").read_text())
    except (OSError, ValueError):
        return ()
    plans = (doc.get("training_data") or {}).get("plans") or []
    return tuple(tuple(str(s) for s in p) for p in plans if p)


def trained_instructions(checkpoint: str | Path) -> tuple[str, ...]:
    """Per trained plan (trained_plans' order), the instruction its demos were most often given
    (training_data.plan_instructions, written by `train sft`); () when the checkpoint records none."""
    import json

    try:
        doc = json.loads((Path(checkpoint) / "config.json").read_text())
    except (OSError, ValueError):
        return ()
    return tuple(str(s) for s in (doc.get("training_data") or {}).get("plan_instructions") or [])


class InstructionMap:
    """A user's wording -> the wording the policy was trained with for the task it names.

    The tiny backbone trained from scratch has no language prior: an instruction it never saw
    derails it even when the subtask is right (issue 26). So where `match_known_plan` finds the
    trained plan an instruction names, the policy is given that plan's training instruction
    instead (the user's words still drive the plan, the reports and the logs); an instruction
    that names no trained plan, or several, is passed on unchanged. So is one that could mean
    another task on the same objects (`plain_wording`): a negation or a removal word, an object
    or colour word the plan does not name, or the target named before the moved object ("put
    the bowl on the red cube"): the policy gets those words as they were said."""

    def __init__(self, plans: Sequence[Sequence[str]], instructions: Sequence[str]) -> None:
        if len(plans) != len(instructions):
            raise ValueError(f"{len(plans)} plans but {len(instructions)} plan instructions")
        self.plans = tuple(tuple(p) for p in plans)
        self.instructions = tuple(instructions)
        self._cache: dict[str, str] = {}

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path) -> "InstructionMap | None":
        plans, texts = trained_plans(checkpoint), trained_instructions(checkpoint)
        return cls(plans, texts) if plans and len(texts) == len(plans) else None

    def __call__(self, instruction: str) -> str:
        out = self._cache.get(instruction)
        if out is None:
            try:
                plan = match_known_plan(instruction, self.plans)
                out = self.instructions[self.plans.index(plan)] if plain_wording(instruction, plan) else instruction
            except NoKnownPlan:
                out = instruction
            if len(self._cache) < 4096:  # a server hears many wordings: keep the memory bounded
                self._cache[instruction] = out
        return out


# Words that turn a wording of a pick-and-place into another task on the same objects.
_OTHER_TASK_WORDS = frozenset(
    "not dont don't never no without out off remove removing away empty except instead from".split()
)


def plain_wording(instruction: str, plan: Sequence[str]) -> bool:
    """Is `instruction` plainly the task of `plan`: no negation or removal word, no object or
    colour word (SYNONYMS) that the plan's objects do not name, and the moved object named first?"""
    raw = re.findall(r"[a-z']+", instruction.lower())
    if any(w in _OTHER_TASK_WORDS or w.replace("'", "") in _OTHER_TASK_WORDS for w in raw):
        return False
    objects = plan_objects(plan)
    plan_words = [p for o in objects for p in _words(o)]
    words = _words(instruction)
    for w in words:
        if singular(w) in _GROUP_OF and not any(same_word(w, p) for p in plan_words):
            return False  # another object or colour: "the red ball and the green cube", "the plate"
    firsts = []
    for o in objects:
        noun = _words(o)[-1]
        hits = [i for i, w in enumerate(words) if same_word(w, noun)]
        firsts.append(hits[0] if hits else len(words))
    return firsts == sorted(firsts)
