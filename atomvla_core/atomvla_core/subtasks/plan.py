"""Runtime subtask plans: the ordered atomic subtasks the monitor walks through for an instruction.

Sources, in the order `make_plan` tries them: a plan file (YAML/JSON), the LLM planner (any
OpenAI-compatible endpoint, text only), rule-based templates for common instruction forms, and,
when the plans the policy was trained on are known (`known_plans`: a checkpoint's training data,
or a sim task's own plan), the trained plan whose objects the instruction names
(known_plans.py). Every step is normalised to the same canonical vocabulary the annotations use;
with known plans, an LLM or template plan is taken only if each of its steps is one the policy
was trained on, so the policy is never handed subtask text it has not seen: a wording that fits
no trained plan is a PlanError that says so.

Plan file (YAML or JSON), either form:
    plans:
      - instruction: put the red cube into the bowl
        steps: [Pick up the red cube, Place the red cube into the bowl]
        timeouts_s: [20, 25]          # optional, per step
    # or a plain mapping   "put the red cube into the bowl": [Pick up the red cube, ...]
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from atomvla_core.subtasks.answer_json import parse_tasks_answer
from atomvla_core.subtasks.instruction import InstructionParseError, instruction_steps
from atomvla_core.subtasks.prompts import PLANNER_SYSTEM, planner_user_text
from atomvla_core.subtasks.schema import MAX_SUBTASKS, AnnotationError, SubtaskValidationError
from atomvla_core.subtasks.validate import ValidationConfig, validate_subtasks
from atomvla_core.subtasks.vocabulary import normalize_text, object_mentions

log = logging.getLogger("atomvla.subtasks.plan")


class PlanError(ValueError):
    """No usable plan for an instruction (the reason says which source failed how)."""


@dataclass(frozen=True)
class SubtaskPlan:
    instruction: str
    steps: tuple[str, ...]
    source: str  # "file:<path>", "llm:<model>", "template"
    timeouts_s: tuple[float | None, ...] | None = None  # per step; None: the tracker's default

    def __post_init__(self) -> None:
        if not 1 <= len(self.steps) <= MAX_SUBTASKS:
            raise PlanError(f"a plan has 1-{MAX_SUBTASKS} steps, got {len(self.steps)}")
        if self.timeouts_s is not None and len(self.timeouts_s) != len(self.steps):
            raise PlanError(f"{len(self.timeouts_s)} timeouts for {len(self.steps)} steps")

    def __len__(self) -> int:
        return len(self.steps)

    def timeout_for(self, i: int, default: float | None) -> float | None:
        if self.timeouts_s is None or self.timeouts_s[i] is None:
            return default
        return self.timeouts_s[i]


def normalize_steps(steps: Sequence[str], instruction: str) -> tuple[tuple[str, ...], list[str]]:
    """Canonical vocabulary form of plan steps, with the same repairs and merges as annotations
    (frames play no part: each step gets a dummy one-frame span). Raises PlanError."""
    if not steps:
        raise PlanError("the plan has no steps")
    raw = [{"instruction": s, "start_frame": i, "end_frame": i} for i, s in enumerate(steps)]
    try:
        res = validate_subtasks(raw, len(raw), instruction, config=ValidationConfig(min_subtasks=1))
    except SubtaskValidationError as e:
        raise PlanError(e.reason) from None
    return tuple(s.instruction for s in res.subtasks), list(res.repairs)


def plan_from_template(instruction: str) -> SubtaskPlan:
    try:
        steps = instruction_steps(instruction)
    except InstructionParseError as e:
        raise PlanError(str(e)) from None
    return SubtaskPlan(instruction, tuple(s.text() for s in steps), "template")


def _plans_in(doc: Any) -> list[tuple[str, list[str], list | None]]:
    if isinstance(doc, dict) and "plans" in doc:
        doc = doc["plans"]
    if isinstance(doc, dict) and "instruction" in doc and "steps" in doc:
        doc = [doc]
    out = []
    if isinstance(doc, list):
        for k, entry in enumerate(doc):
            if not (
                isinstance(entry, dict)
                and isinstance(entry.get("instruction"), str)
                and isinstance(entry.get("steps"), list)
            ):
                raise PlanError(f"plan entry {k + 1} needs 'instruction' (text) and 'steps' (list)")
            out.append((entry["instruction"], [str(s) for s in entry["steps"]], entry.get("timeouts_s")))
    elif isinstance(doc, dict):
        for k, v in doc.items():
            if not isinstance(v, list):
                raise PlanError(f"plan for '{k}' must be a list of steps")
            out.append((str(k), [str(s) for s in v], None))
    else:
        raise PlanError("expected a 'plans' list or a mapping instruction -> steps")
    return out


def load_plan_file(path: str | Path, instruction: str) -> SubtaskPlan:
    """The plan for `instruction` (compared case-, space- and punctuation-insensitively)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise PlanError(f"cannot read plan file {p}: {e.strerror}") from None
    try:
        if p.suffix.lower() == ".json":
            doc = json.loads(text)
        else:
            import yaml

            doc = yaml.safe_load(text)
    except Exception as e:  # noqa: BLE001 - yaml and json raise different types
        raise PlanError(f"{p}: not valid {'JSON' if p.suffix.lower() == '.json' else 'YAML'}: {e}") from None
    try:
        entries = _plans_in(doc)
    except PlanError as e:
        raise PlanError(f"{p}: {e}") from None
    want = normalize_text(instruction)
    for instr, steps, timeouts in entries:
        if normalize_text(instr) == want:
            try:
                canon, _ = normalize_steps(steps, instruction)
            except PlanError as e:
                raise PlanError(f"{p}: plan for '{instr}': {e}") from None
            if timeouts is not None and len(canon) != len(steps):
                raise PlanError(f"{p}: plan for '{instr}': steps were merged, so its timeouts_s no longer line up")
            tt = tuple(None if t is None else float(t) for t in timeouts) if timeouts is not None else None
            return SubtaskPlan(instruction, canon, f"file:{p}", tt)
    raise PlanError(f"{p} has no plan for '{instruction}' ({len(entries)} plans)")


def plan_with_llm(instruction: str, client) -> SubtaskPlan:
    """Ask an OpenAI-compatible chat endpoint (llm_client.OpenAIChatClient) for the plan."""
    msgs = [
        {"role": "system", "content": PLANNER_SYSTEM},
        {"role": "user", "content": planner_user_text(instruction, object_mentions(instruction))},
    ]
    try:
        answer = client.chat(msgs)
        tasks = parse_tasks_answer(answer)
    except AnnotationError as e:
        raise PlanError(f"LLM planner: {e.reason}") from None
    steps = [t if isinstance(t, str) else (t.get("instruction") if isinstance(t, dict) else None) for t in tasks]
    if any(not isinstance(s, str) for s in steps):
        raise PlanError("LLM planner: every task needs an 'instruction' text")
    canon, repairs = normalize_steps(steps, instruction)  # type: ignore[arg-type]
    if repairs:
        log.info("LLM plan repaired: %s", "; ".join(repairs))
    return SubtaskPlan(instruction, canon, f"llm:{getattr(client, 'model', '?')}")


def make_plan(
    instruction: str,
    *,
    plan_file: str | Path | None = None,
    llm_client=None,
    use_templates: bool = True,
    known_plans: Sequence[Sequence[str]] | None = None,
) -> SubtaskPlan:
    """First plan that works: plan file, then LLM planner, then templates, then (with known_plans)
    the trained plan the instruction names. PlanError lists why each failed."""
    from .known_plans import NoKnownPlan, match_known_plan, plan_vocabulary

    errors: list[str] = []
    vocab = plan_vocabulary(known_plans) if known_plans else None

    def trained(plan: SubtaskPlan, source: str) -> SubtaskPlan:
        unknown = [s for s in plan.steps if vocab is not None and s not in vocab]
        if unknown:
            raise PlanError(f"{source} gave steps the policy was not trained on: {unknown}")
        return plan

    if plan_file:
        try:
            return load_plan_file(plan_file, instruction)  # the user's own plan: taken as written
        except PlanError as e:
            errors.append(f"plan file: {e}")
    if llm_client is not None:
        try:
            return trained(plan_with_llm(instruction, llm_client), "LLM planner")
        except PlanError as e:
            errors.append(str(e))
    if use_templates:
        try:
            return trained(plan_from_template(instruction), "template")
        except PlanError as e:
            errors.append(f"template: {e}")
    if known_plans:
        try:
            return SubtaskPlan(instruction, match_known_plan(instruction, known_plans), "known plan")
        except NoKnownPlan as e:
            errors.append(f"known plans: {e}")
    raise PlanError(f"no plan for '{instruction}': " + ("; ".join(errors) or "no source enabled"))
