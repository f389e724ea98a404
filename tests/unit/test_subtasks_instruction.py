"""Object names and rule-based steps read from high-level instructions."""

from __future__ import annotations

import pytest

from atomvla_core.subtasks.instruction import InstructionParseError, instruction_steps
from atomvla_core.subtasks.vocabulary import VocabularyError, object_mentions, parse_step


@pytest.mark.parametrize(
    ("instruction", "steps"),
    [
        ("put the red cube into the bowl", ["Pick up the red cube", "Place the red cube into the bowl"]),
        ("Place the white mug on the left plate.", ["Pick up the white mug", "Place the white mug on the left plate"]),
        (
            "pick up the white mug and place it on the left plate",
            ["Pick up the white mug", "Place the white mug on the left plate"],
        ),
        (
            "Please put the salt and pepper in the box",
            ["Pick up the salt and pepper", "Place the salt and pepper into the box"],
        ),
        (
            "stack the green block on top of the yellow block",
            ["Pick up the green block", "Place the green block on the yellow block"],
        ),
        ("pick up the apple", ["Pick up the apple"]),
        ("open the drawer", ["Open the drawer"]),
        ("shut the top drawer", ["Close the top drawer"]),
        ("push the box to the left", ["Push the box"]),
        ("move the left arm to the bowl", ["Move arm to the bowl"]),
        (
            "put the red cube into the bowl, then put the blue cube on the plate",
            [
                "Pick up the red cube",
                "Place the red cube into the bowl",
                "Pick up the blue cube",
                "Place the blue cube on the plate",
            ],
        ),
        (
            "open the drawer and put the cup in it",
            ["Open the drawer", "Pick up the cup", "Place the cup into the drawer"],
        ),
        (  # "close it" closes what was opened, not the object put in last (drawer_tidy)
            "open the drawer, put the red cube into it and close it",
            ["Open the drawer", "Pick up the red cube", "Place the red cube into the drawer", "Close the drawer"],
        ),
        ("pick up the cube and push it", ["Pick up the cube", "Push the cube"]),
    ],
)
def test_templates(instruction: str, steps: list[str]) -> None:
    assert [s.text() for s in instruction_steps(instruction)] == steps


@pytest.mark.parametrize(
    ("instruction", "match"),
    [
        ("put the cube next to the bowl", "relation 'next to' cannot be said"),
        ("wave at the camera", "no template for 'wave at the camera'"),
        ("", "empty"),
        ("place it on the plate", "refers to nothing"),
    ],
)
def test_template_errors(instruction: str, match: str) -> None:
    with pytest.raises(InstructionParseError, match=match):
        instruction_steps(instruction)


def test_object_mentions() -> None:
    assert object_mentions("Put the red cube into the bowl") == ("red cube", "bowl")
    assert object_mentions("pick up the white mug and place it on the left plate") == ("white mug", "left plate")
    assert object_mentions("put the cup and the plate into the box") == ("cup", "plate", "box")


def test_every_template_step_is_valid_vocabulary() -> None:
    for instr in (
        "put the red cube into the bowl",
        "open the drawer and put the cup in it",
        "push the box to the left",
    ):
        ms = object_mentions(instr)
        for s in instruction_steps(instr):
            ps = parse_step(s.text(), ms, instr)
            assert ps.step == s and ps.notes == ()


def test_parse_step_rejects_with_reason() -> None:
    with pytest.raises(VocabularyError, match="uses verb 'Wiggle' not in the vocabulary"):
        parse_step("Wiggle the cube", ("red cube",), "put the red cube into the bowl")
    with pytest.raises(VocabularyError, match="target 'table' is not named"):
        parse_step("Place the red cube on the table", ("red cube", "bowl"), "put the red cube into the bowl")
