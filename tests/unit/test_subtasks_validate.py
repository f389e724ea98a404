"""Subtask schema validation and unambiguous repair (method.md "Atomic subtasks")."""

from __future__ import annotations

import json

import pytest

from atomvla_core.subtasks.answer_json import parse_tasks_answer
from atomvla_core.subtasks.schema import Subtask, SubtaskParseError, SubtaskValidationError
from atomvla_core.subtasks.validate import check_invariants, validate_answer, validate_subtasks

INSTR = "put the red cube into the bowl"
T = 100
GOOD = [
    {"instruction": "Pick up the red cube", "start_frame": 0, "end_frame": 40},
    {"instruction": "Place the red cube into the bowl", "start_frame": 41, "end_frame": 99},
]
GOOD_SUBS = (Subtask("Pick up the red cube", 0, 40), Subtask("Place the red cube into the bowl", 41, 99))


def _v(raw, instruction=INSTR, n=T, **kw):
    return validate_subtasks(raw, n, instruction, **kw)


def _rows(*spec):
    return [{"instruction": i, "start_frame": s, "end_frame": e} for i, s, e in spec]


def test_valid_answer_is_unchanged() -> None:
    res = _v(GOOD)
    assert res.subtasks == GOOD_SUBS and res.repairs == () and not res.repaired
    assert check_invariants(res.subtasks, T, INSTR) == []
    assert _v(list(GOOD_SUBS), repair=False).subtasks == GOOD_SUBS


@pytest.mark.parametrize(
    "text",
    [
        json.dumps({"tasks": GOOD}),
        "```json\n" + json.dumps({"tasks": GOOD}, indent=2) + "\n```",
        "Here is the segmentation:\n" + json.dumps({"tasks": GOOD}) + "\nLet me know if you need more.",
        "```\n" + json.dumps({"tasks": GOOD}) + "\n``` trailing words {not json}",
        json.dumps(GOOD),
        json.dumps({"subtasks": GOOD}),
    ],
    ids=["plain", "fenced", "prose-around", "fence-trailing", "bare-list", "subtasks-key"],
)
def test_answer_formats_are_read(text: str) -> None:
    assert validate_answer(text, T, INSTR).subtasks == GOOD_SUBS


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('{"tasks": [{"instruction": "Pick up the red cube", "start_frame": 0, "end_fr', "truncated JSON"),
        ("I cannot see the robot in these frames.", "not JSON"),
        ('{"segments": []}', "no 'tasks' list \\(keys: segments\\)"),
        ("", "empty"),
    ],
)
def test_unreadable_answers_are_rejected(text: str, match: str) -> None:
    with pytest.raises(SubtaskParseError, match=match):
        parse_tasks_answer(text)


def test_off_by_one_gap_and_overlap_are_repaired() -> None:
    for second_start in (40, 42):  # overlap of 1, gap of 1
        res = _v(_rows(("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", second_start, 99)))
        assert res.subtasks[0].end_frame == second_start - 1 and res.subtasks[1].start_frame == second_start
        assert res.repaired and ("overlap of 1" in res.repairs[0] or "gap of 1" in res.repairs[0])


def test_edges_are_clipped_and_extended() -> None:
    res = _v(_rows(("Pick up the red cube", 5, 40), ("Place the red cube into the bowl", 41, 130)))
    assert res.subtasks == GOOD_SUBS
    assert any("clipped to the last frame 99" in r for r in res.repairs)
    assert any("extended to frame 0" in r for r in res.repairs)
    res = _v(_rows(("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 41, 90)))
    assert res.subtasks == GOOD_SUBS and "extended to the last frame 99" in res.repairs[0]


def test_unsorted_answer_is_reordered() -> None:
    res = _v(list(reversed(GOOD)))
    assert res.subtasks == GOOD_SUBS and res.repairs == ("subtasks reordered by start_frame",)


def test_case_whitespace_synonyms_and_short_names_are_normalized() -> None:
    res = _v(_rows(("  pick UP   the Red Cube. ", 0, 40), ("put it in the bowl", 41, 99)))
    assert res.subtasks == GOOD_SUBS
    res = _v(_rows(("Grasp the cube", 0, 40), ("Place the cube into the bowl", 41, 99)))
    assert res.subtasks == GOOD_SUBS
    assert "verb 'Grasp' -> 'Pick up'" in res.repairs[0] and "'cube' -> 'red cube'" in res.repairs[0]


def test_approach_and_grasp_merge_into_pick_up() -> None:
    res = _v(
        _rows(
            ("Move arm to the red cube", 0, 20),
            ("Pick up the red cube", 21, 40),
            ("Move arm to the bowl", 41, 80),
            ("Release the red cube", 81, 99),
        )
    )
    assert res.subtasks == GOOD_SUBS
    assert any("approach + grasp" in r for r in res.repairs) and any("move + release" in r for r in res.repairs)


def test_missing_bounds_follow_from_neighbours() -> None:
    res = _v(
        [
            {"instruction": "Pick up the red cube", "start_frame": 0},
            {"instruction": "Place the red cube into the bowl", "start_frame": 41},
        ]
    )
    assert res.subtasks == GOOD_SUBS
    res = _v(_rows(("Pick up the red cube", "0", "40"), ("Place the red cube into the bowl", 41.0, 99)))
    assert res.subtasks == GOOD_SUBS


@pytest.mark.parametrize(
    ("rows", "instruction", "match"),
    [
        (
            (("Rotate the red cube", 0, 40), ("Place the red cube into the bowl", 41, 99)),
            INSTR,
            r"^subtask 1 'Rotate the red cube' uses verb 'Rotate' not in the vocabulary",
        ),
        (
            (("Pick up the banana", 0, 40), ("Place the red cube into the bowl", 41, 99)),
            INSTR,
            r"subtask 1 'Pick up the banana': object 'banana' is not named in the instruction .* \(its objects: 'red cube', 'bowl'\)",
        ),
        (
            (("Pick up the cube", 0, 40), ("Place the cube into the bowl", 41, 99)),
            "put the red cube and the blue cube into the bowl",
            r"object 'cube' is ambiguous: the instruction names 'red cube' and 'blue cube'",
        ),
        (
            (("Pick up the red cube", 0, 30), ("Place the red cube into the bowl", 41, 99)),
            INSTR,
            r"gap of 10 frames between subtask 1 \(ends 30\)",
        ),
        (
            (("Pick up the red cube", 0, 60), ("Place the red cube into the bowl", 41, 99)),
            INSTR,
            r"overlap of 20 frames",
        ),
        ((("Pick up the red cube", 0, 99),), INSTR, r"1 subtask; method.md needs 2-5"),
        ((("Move arm to the red cube", 0, 50), ("Pick up the red cube", 51, 99)), INSTR, r"1 subtask after merging"),
        (
            (("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 41, 60)),
            INSTR,
            r"frames 61..99 are not covered",
        ),
        (
            (("Pick up the red cube", 40, 10), ("Place the red cube into the bowl", 41, 99)),
            INSTR,
            r"ends \(frame 10\) before it starts",
        ),
        (
            (("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 140, 199)),
            INSTR,
            r"starts at frame 140 but the episode has only 100 frames",
        ),
        (
            (("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 0, 99)),
            INSTR,
            r"both start at frame 0",
        ),
        ((("Pick up the red cube", 0, 40), ("Place the red cube", 41, 99)), "pick up the red cube", r"has no target"),
        (
            (("Place it into the bowl", 0, 40), ("Pick up the red cube", 41, 99)),
            INSTR,
            r"says 'it' before any object was picked",
        ),
    ],
)
def test_rejections_carry_a_specific_reason(rows, instruction: str, match: str) -> None:
    with pytest.raises(SubtaskValidationError, match=match) as ei:
        _v(_rows(*rows), instruction=instruction)
    assert ei.value.reason == str(ei.value)


def test_too_many_subtasks_are_rejected() -> None:
    instr = "put the red cube into the bowl, then put the blue cube into the box, then push the plate"
    rows = _rows(
        ("Pick up the red cube", 0, 9),
        ("Place the red cube into the bowl", 10, 19),
        ("Pick up the blue cube", 20, 29),
        ("Place the blue cube into the box", 30, 39),
        ("Move arm to the plate", 40, 49),
        ("Push the plate", 50, 99),
    )
    with pytest.raises(SubtaskValidationError, match="6 subtasks; method.md needs 2-5"):
        _v(rows, instruction=instr)


def test_strict_mode_refuses_what_it_would_repair() -> None:
    with pytest.raises(SubtaskValidationError, match="needs repair: .*clipped"):
        _v(_rows(("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 41, 100)), repair=False)


def test_bad_field_types_are_rejected() -> None:
    with pytest.raises(SubtaskValidationError, match="subtask 2 end_frame 'end' is not an integer"):
        _v(_rows(("Pick up the red cube", 0, 40), ("Place the red cube into the bowl", 41, "end")))
    with pytest.raises(SubtaskValidationError, match="subtask 1 has no instruction text"):
        _v([{"start_frame": 0, "end_frame": 40}, GOOD[1]])
    with pytest.raises(SubtaskValidationError, match="subtask 2 is str"):
        _v([GOOD[0], "Place the red cube"])


def test_check_invariants_names_each_violation() -> None:
    bad = [Subtask("Pick up the cube", 1, 40), Subtask("Place the red cube into the bowl", 42, 98)]
    problems = check_invariants(bad, T, INSTR)
    assert any("starts at 1" in p for p in problems)
    assert any("ends at 98" in p for p in problems)
    assert any("not contiguous" in p for p in problems)
    assert any("not in canonical vocabulary form" in p for p in problems)
    merged = [Subtask("Move arm to the red cube", 0, 40), Subtask("Pick up the red cube", 41, 99)]
    assert any("should be one" in p for p in check_invariants(merged, T, INSTR))
