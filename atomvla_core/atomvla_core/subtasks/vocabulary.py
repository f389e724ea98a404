"""The standardized subtask vocabulary of method.md and object names taken from the instruction.

Canonical forms (what the policy is trained and run with):
    "Pick up the <object>"
    "Place the <object> into the <target>" / "Place the <object> on the <target>"
    "Move arm to <location>"
    "Open the <object>" / "Close the <object>" / "Push the <object>"
<object> and <target> are noun phrases of the high-level instruction ("red cube", "left plate").
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PICK, PLACE, MOVE, OPEN, CLOSE, PUSH = "Pick up", "Place", "Move arm to", "Open", "Close", "Push"
VERBS: tuple[str, ...] = (PICK, PLACE, MOVE, OPEN, CLOSE, PUSH)
PLACE_PREPOSITIONS = ("into", "on")

ARTICLES = frozenset({"the", "a", "an", "this", "that"})
PRONOUNS = frozenset({"it", "them", "its"})
# Words that separate noun phrases in an instruction: verbs, prepositions, conjunctions, fillers.
_SEPARATORS = (
    frozenset(
        """
    put place pick picks picking grasp grab lift take move moves open close shut push press pull drop set
    stack insert bring transfer reach approach go release slide turn hang pour wipe fold put down lay
    up down into in inside onto on top of to toward towards from at with under over next behind front near
    above below beside between off out away and then it them its please carefully gently slowly quickly
    """.split()
    )
    | ARTICLES
)


def normalize_text(text: str) -> str:
    """Lower-case, single spaces, no surrounding punctuation: the form instructions are compared in."""
    t = re.sub(r"[\s_]+", " ", text.strip().lower())
    return t.strip(" .!?;:,\"'")


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9][a-z0-9\-']*", text.lower())


def object_mentions(instruction: str) -> tuple[str, ...]:
    """Noun phrases of the instruction, in order of appearance ("put the red cube into the bowl"
    -> ("red cube", "bowl")). Subtask object names must be one of these."""
    out: list[str] = []
    cur: list[str] = []
    words = _words(instruction) + ["."]
    for i, w in enumerate(words):
        # "salt and pepper" is one object; "the cup and the plate" / "... and put" are not.
        joins = w == "and" and cur and words[i + 1] not in _SEPARATORS and words[i + 1] != "."
        if joins:
            cur.append(w)
        elif w in _SEPARATORS or w == ".":
            if cur:
                phrase = " ".join(cur)
                if phrase not in out:
                    out.append(phrase)
                cur = []
        else:
            cur.append(w)
    return tuple(out)


def strip_article(phrase: str) -> str:
    words = phrase.split()
    while words and words[0] in ARTICLES:
        words = words[1:]
    return " ".join(words)


@dataclass(frozen=True)
class Step:
    """One atomic step in canonical terms. For MOVE, `obj` is the location text."""

    verb: str
    obj: str
    target: str | None = None
    prep: str | None = None

    def text(self) -> str:
        if self.verb == PLACE:
            return f"Place the {self.obj} {self.prep} the {self.target}"
        if self.verb == MOVE:
            return f"Move arm to {self.obj}"
        return f"{self.verb} the {self.obj}"


class VocabularyError(ValueError):
    """A subtask instruction that is not in the vocabulary or names an unknown object."""


def resolve_object(phrase: str, mentions: tuple[str, ...], what: str, instruction: str) -> tuple[str, str | None]:
    """Map a phrase to a mention of the instruction. Returns (mention, repair note or None).

    Exact match (articles and case ignored) is valid; a shorter name that ends exactly one mention
    ("cube" with only "red cube" in the instruction) is repaired to that mention; anything else is
    rejected, because picking among several candidates (or inventing one) would be a guess.
    """
    p = strip_article(normalize_text(phrase))
    if not p:
        raise VocabularyError(f"names no {what}")
    if p in mentions:
        return p, None
    ends = [m for m in mentions if m.endswith(" " + p)]
    if len(ends) == 1:
        return ends[0], f"{what} '{p}' -> '{ends[0]}' (the only one in the instruction)"
    listing = ", ".join(f"'{m}'" for m in mentions) or "none"
    if len(ends) > 1:
        options = " and ".join(f"'{m}'" for m in ends)
        raise VocabularyError(f"{what} '{p}' is ambiguous: the instruction names {options}")
    raise VocabularyError(f"{what} '{p}' is not named in the instruction '{instruction}' (its objects: {listing})")


_PREP_INTO = r"into|inside of|inside|in"
_PREP_ON = r"on top of|onto|on"
_PLACE_VERBS = r"place|put down|put|set down|set|drop|deposit|lay down|lay|insert|stack"
_PICK_SYNONYMS = r"grasp|grab|lift up|lift|pick|take"
_MOVE_PREFIX = (
    r"move (?:the )?(?:(?:left|right) )?(?:arm|gripper|hand|end effector) (?:to|towards|toward)"
    r"|move to|go to|reach for|reach|approach|move towards|move toward"
)
_RELEASE = r"release|let go of|open (?:the )?gripper (?:to release|over)"

_PATTERNS: tuple[tuple[str, re.Pattern], ...] = tuple(
    (kind, re.compile(rx, re.IGNORECASE))
    for kind, rx in (
        ("pick", r"^pick up (?P<obj>.+)$"),
        ("pick_syn", r"^pick (?P<obj>.+?) up$"),
        ("place", rf"^(?P<verb>{_PLACE_VERBS}) (?P<obj>.+?) (?P<prep>{_PREP_INTO}|{_PREP_ON}) (?P<tgt>.+)$"),
        ("place_notarget", rf"^(?P<verb>{_PLACE_VERBS}) (?P<obj>.+)$"),
        ("release", rf"^(?P<verb>{_RELEASE}) (?P<obj>.+)$"),
        ("move", rf"^(?P<verb>{_MOVE_PREFIX}) (?P<obj>.+)$"),
        ("pick_syn", rf"^(?P<verb>{_PICK_SYNONYMS}) (?P<obj>.+)$"),
        ("open", r"^open (?P<obj>.+)$"),
        ("close", r"^(?P<verb>close|shut) (?P<obj>.+)$"),
        ("push", r"^push (?P<obj>.+)$"),
    )
)


def place_prep(word: str) -> str:
    return "into" if re.fullmatch(_PREP_INTO, word.lower()) else "on"


@dataclass(frozen=True)
class ParsedStep:
    """A subtask instruction read against the vocabulary, before context-dependent resolution."""

    kind: str  # pick, place, place_notarget, release, move, open, close, push (+ '_syn' noted)
    step: Step | None  # None when the target must come from context (place_notarget, release)
    obj_phrase: str
    notes: tuple[str, ...]


def parse_step(text: str, mentions: tuple[str, ...], instruction: str) -> ParsedStep:
    """Read one subtask instruction. Raises VocabularyError with the reason when it cannot be read.

    Pronoun objects ("it") are returned unresolved (obj 'it'): the caller knows the context.
    """
    raw = text
    t = re.sub(r"\s+", " ", text.strip()).rstrip(" .!;")
    notes: list[str] = []
    for kind, rx in _PATTERNS:
        m = rx.match(t)
        if not m:
            continue
        g = m.groupdict()
        obj_phrase = g["obj"]

        def obj(phrase: str, what: str = "object") -> str:
            p = strip_article(normalize_text(phrase))
            if p in PRONOUNS:
                return p
            mention, note = resolve_object(phrase, mentions, what, instruction)
            if note:
                notes.append(note)
            return mention

        if kind == "pick_syn":
            notes.append(f"verb '{g.get('verb') or 'pick ... up'}' -> 'Pick up'")
            kind = "pick"
        if kind == "pick":
            return ParsedStep("pick", Step(PICK, obj(obj_phrase)), obj_phrase, tuple(notes))
        if kind == "place":
            if g["verb"].lower() != "place":
                notes.append(f"verb '{g['verb']}' -> 'Place'")
            prep = place_prep(g["prep"])
            if prep != g["prep"].lower():
                notes.append(f"preposition '{g['prep']}' -> '{prep}'")
            step = Step(PLACE, obj(obj_phrase), obj(g["tgt"], "target"), prep)
            return ParsedStep("place", step, obj_phrase, tuple(notes))
        if kind in ("place_notarget", "release"):
            return ParsedStep(kind, None, obj(obj_phrase), tuple(notes))
        if kind == "move":
            if g["verb"].lower() != "move arm to":
                notes.append(f"'{g['verb']}' -> 'Move arm to'")
            loc = normalize_text(obj_phrase)
            bare = strip_article(loc)
            if bare in mentions:
                loc = f"the {bare}"
            else:
                ends = [mm for mm in mentions if mm.endswith(" " + bare)]
                if len(ends) == 1:
                    notes.append(f"location '{bare}' -> '{ends[0]}' (the only one in the instruction)")
                    loc = f"the {ends[0]}"
            return ParsedStep("move", Step(MOVE, loc), obj_phrase, tuple(notes))
        if kind == "close" and g["verb"].lower() != "close":
            notes.append(f"verb '{g['verb']}' -> 'Close'")
        verb = {"open": OPEN, "close": CLOSE, "push": PUSH}[kind]
        return ParsedStep(kind, Step(verb, obj(obj_phrase)), obj_phrase, tuple(notes))
    first = t.split(" ")[0] if t else ""
    if not first:
        raise VocabularyError("is empty")
    vocab = ", ".join(f"'{v}'" for v in VERBS)
    raise VocabularyError(f"'{raw.strip()}' uses verb '{first}' not in the vocabulary ({vocab})")
