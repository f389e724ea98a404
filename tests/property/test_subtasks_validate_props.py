"""Invariants of subtask validation/repair, checked on generated segmentations (hypothesis)."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atomvla_core.subtasks.answer_json import parse_tasks_answer
from atomvla_core.subtasks.schema import Subtask, SubtaskValidationError
from atomvla_core.subtasks.validate import check_invariants, mergeable, validate_subtasks
from atomvla_core.subtasks.vocabulary import object_mentions, parse_step

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])

INSTRUCTIONS = (
    "put the red cube into the bowl, then push the blue box",
    "pick up the white mug and place it on the left plate",
    "open the top drawer and put the green apple in it",
)


def _pool(instruction: str) -> list[str]:
    ms = object_mentions(instruction)
    out = ["Move arm to home position"]
    for o in ms:
        out += [f"Pick up the {o}", f"Push the {o}", f"Open the {o}", f"Close the {o}", f"Move arm to the {o}"]
        out += [f"Place the {o} {p} the {t}" for t in ms if t != o for p in ("into", "on")]
    return out


def _step(text: str, instruction: str):
    return parse_step(text, object_mentions(instruction), instruction).step


@st.composite
def valid_segmentations(draw):
    instruction = draw(st.sampled_from(INSTRUCTIONS))
    pool = _pool(instruction)
    k = draw(st.integers(2, 5))
    steps: list[str] = []
    for j in draw(st.lists(st.integers(0, len(pool) - 1), min_size=k, max_size=k)):
        # shift to the next pool entry until it does not merge with the previous step
        while steps and mergeable(_step(steps[-1], instruction), _step(pool[j], instruction)):
            j = (j + 1) % len(pool)
        steps.append(pool[j])
    T = draw(st.integers(k, 400))
    cuts = sorted(draw(st.sets(st.integers(1, T - 1), min_size=k - 1, max_size=k - 1)))
    starts = [0] + cuts
    ends = [c - 1 for c in cuts] + [T - 1]
    return instruction, T, [Subtask(s, a, b) for s, a, b in zip(steps, starts, ends, strict=True)]


@SETTINGS
@given(valid_segmentations())
def test_valid_inputs_are_unchanged(case) -> None:
    instruction, T, subs = case
    assert check_invariants(subs, T, instruction) == []
    res = validate_subtasks([s.to_json() for s in subs], T, instruction)
    assert res.subtasks == tuple(subs) and res.repairs == ()
    assert validate_subtasks(subs, T, instruction, repair=False).subtasks == tuple(subs)


@SETTINGS
@given(valid_segmentations(), st.data())
def test_off_by_one_ends_and_shuffles_restore_the_original(case, data) -> None:
    instruction, T, subs = case
    rows = [s.to_json() for s in subs]
    i = data.draw(st.integers(0, len(rows) - 2))
    delta = data.draw(st.sampled_from([-1, 1]))
    if rows[i]["end_frame"] + delta >= rows[i]["start_frame"]:
        rows[i]["end_frame"] += delta
    rows = data.draw(st.permutations(rows))
    res = validate_subtasks(rows, T, instruction)
    assert res.subtasks == tuple(subs)


_VERB_NOISE = st.sampled_from(["", "upper", "lower", "spaces", "period"])


def _noisy(text: str, how: str) -> str:
    return {
        "upper": text.upper(),
        "lower": text.lower(),
        "spaces": "  " + text.replace(" ", "   ") + " ",
        "period": text + ".",
    }.get(how, text)


@SETTINGS
@given(valid_segmentations(), st.data())
def test_any_repaired_result_satisfies_every_invariant(case, data) -> None:
    instruction, T, subs = case
    rows = []
    for s in subs:
        rows.append(
            {
                "instruction": _noisy(s.instruction, data.draw(_VERB_NOISE)),
                "start_frame": max(0, s.start_frame + data.draw(st.integers(-3, 3))),
                "end_frame": s.end_frame + data.draw(st.integers(-3, 3)),
            }
        )
    if data.draw(st.booleans()):
        rows.insert(
            0, {"instruction": "Move arm to the " + object_mentions(instruction)[0], "start_frame": 0, "end_frame": 0}
        )
    try:
        res = validate_subtasks(data.draw(st.permutations(rows)), T, instruction)
    except SubtaskValidationError as e:
        assert e.reason
        return
    assert check_invariants(res.subtasks, T, instruction) == []


_WORDS = st.sampled_from(
    [
        "pick",
        "up",
        "Place",
        "the",
        "red",
        "cube",
        "into",
        "bowl",
        "grasp",
        "it",
        "Move",
        "arm",
        "to",
        "push",
        "box",
        "Open",
        "drawer",
        "on",
        "release",
        "lift",
        "banana",
        "Rotate",
        "blue",
        "white",
        "mug",
        "left",
        "plate",
    ]
)


@SETTINGS
@given(
    st.sampled_from(INSTRUCTIONS + ("put the red cube into the bowl",)),
    st.lists(
        st.fixed_dictionaries(
            {
                "instruction": st.lists(_WORDS, min_size=1, max_size=7).map(" ".join),
                "start_frame": st.one_of(st.integers(-5, 300), st.none(), st.just("12")),
                "end_frame": st.one_of(st.integers(-5, 300), st.none(), st.floats(0, 300)),
            }
        ),
        min_size=0,
        max_size=8,
    ),
    st.integers(1, 300),
)
def test_arbitrary_answers_are_repaired_or_rejected_never_crash(instruction, rows, T) -> None:
    try:
        res = validate_subtasks(rows, T, instruction)
    except SubtaskValidationError as e:
        assert e.reason
        return
    assert check_invariants(res.subtasks, T, instruction) == []


@SETTINGS
@given(
    valid_segmentations(),
    st.text(st.characters(blacklist_characters="{}[]`"), max_size=40),
    st.text(st.characters(blacklist_characters="{}[]`"), max_size=40),
)
def test_json_is_found_in_any_surrounding_prose(case, before, after) -> None:
    _instruction, _T, subs = case
    tasks = [s.to_json() for s in subs]
    assert parse_tasks_answer(before + json.dumps({"tasks": tasks}) + after) == tasks
