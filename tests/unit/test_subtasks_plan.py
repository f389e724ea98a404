"""Runtime subtask plans: plan files, LLM planner (fake client), templates, fallback order."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from atomvla_core.subtasks.plan import (
    PlanError,
    SubtaskPlan,
    load_plan_file,
    make_plan,
    plan_from_template,
    plan_with_llm,
)

INSTR = "put the red cube into the bowl"


class FakeClient:
    model = "fake-planner"

    def __init__(self, answer: str) -> None:
        self.answer = answer
        self.messages: list = []

    def chat(self, messages):
        self.messages.append(messages)
        return self.answer


def test_template_plan() -> None:
    plan = plan_from_template(INSTR)
    assert plan.steps == ("Pick up the red cube", "Place the red cube into the bowl") and plan.source == "template"
    with pytest.raises(PlanError, match="no template"):
        plan_from_template("do a backflip")


def test_yaml_plan_file_with_timeouts(tmp_path: Path) -> None:
    f = tmp_path / "plans.yaml"
    f.write_text(
        "plans:\n"
        "  - instruction: Put the red cube into the bowl.\n"
        "    steps: [grasp the cube, put it in the bowl]\n"
        "    timeouts_s: [20, 25]\n"
        "  - instruction: open the drawer\n"
        "    steps: [Move arm to the drawer, Open the drawer]\n"
    )
    plan = load_plan_file(f, INSTR)
    assert plan.steps == ("Pick up the red cube", "Place the red cube into the bowl")
    assert plan.timeouts_s == (20.0, 25.0) and plan.timeout_for(1, 30.0) == 25.0
    assert load_plan_file(f, "open the drawer").timeout_for(0, 30.0) == 30.0
    with pytest.raises(PlanError, match="has no plan for 'push the box'"):
        load_plan_file(f, "push the box")


def test_json_mapping_plan_file_and_bad_steps(tmp_path: Path) -> None:
    f = tmp_path / "plans.json"
    f.write_text(json.dumps({INSTR: ["Pick up the red cube", "Throw the red cube"]}))
    with pytest.raises(PlanError, match="uses verb 'Throw' not in the vocabulary"):
        load_plan_file(f, INSTR)
    (tmp_path / "broken.yaml").write_text("plans: [\n")
    with pytest.raises(PlanError, match="not valid YAML"):
        load_plan_file(tmp_path / "broken.yaml", INSTR)
    with pytest.raises(PlanError, match="cannot read plan file"):
        load_plan_file(tmp_path / "missing.yaml", INSTR)


def test_llm_planner_is_text_only_and_normalized() -> None:
    client = FakeClient(
        '```json\n{"tasks": [{"instruction": "Approach the red cube"}, {"instruction": "pick up the red cube"}, {"instruction": "Place the red cube into the bowl"}]}\n```'
    )
    plan = plan_with_llm(INSTR, client)
    assert plan.steps == ("Pick up the red cube", "Place the red cube into the bowl")  # approach + grasp merged
    assert plan.source == "llm:fake-planner"
    sent = client.messages[0]
    assert all(isinstance(m["content"], str) for m in sent)  # no images
    assert INSTR in sent[1]["content"]
    with pytest.raises(PlanError, match="LLM planner: the answer is not JSON"):
        plan_with_llm(INSTR, FakeClient("I would pick it up."))


def test_make_plan_tries_file_then_llm_then_template(tmp_path: Path) -> None:
    f = tmp_path / "plans.yaml"
    f.write_text(f"'{INSTR}': [Pick up the red cube, Place the red cube on the bowl]\n")
    assert make_plan(INSTR, plan_file=f, llm_client=FakeClient("junk")).source.startswith("file:")
    good_llm = FakeClient('{"tasks": ["Pick up the red cube", "Place the red cube into the bowl"]}')
    assert make_plan(INSTR, plan_file=tmp_path / "none.yaml", llm_client=good_llm).source == "llm:fake-planner"
    assert make_plan(INSTR, llm_client=FakeClient("junk")).source == "template"
    with pytest.raises(PlanError, match="plan file: .*; LLM planner: .*; template: no template"):
        make_plan("do a backflip", plan_file=f, llm_client=FakeClient("junk"))


def test_plan_invariants() -> None:
    with pytest.raises(PlanError, match="1-5 steps"):
        SubtaskPlan(INSTR, (), "x")
    with pytest.raises(PlanError, match="2 timeouts for 1 steps"):
        SubtaskPlan(INSTR, ("Pick up the red cube",), "x", (1.0, 2.0))
