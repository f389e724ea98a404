"""Reading an annotator's JSON answer {"tasks": [...]} out of whatever text a model returned."""

from __future__ import annotations

import json
import re

from atomvla_core.subtasks.schema import SubtaskParseError

_FENCE = re.compile(r"```[a-zA-Z0-9_-]*\s*\n?(.*?)```", re.DOTALL)
_TASK_KEYS = ("tasks", "subtasks", "steps")


def _excerpt(text: str, n: int = 80) -> str:
    t = " ".join(text.split())
    return t if len(t) <= n else t[: n - 3] + "..."


def _tasks_of(obj: object) -> list | None:
    if isinstance(obj, list):
        return obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(k, str) and k.lower() in _TASK_KEYS and isinstance(v, list):
                return v
    return None


def parse_tasks_answer(text: str) -> list:
    """The task list of an answer: plain JSON, JSON in a code fence, or JSON followed/preceded by
    prose. Raises SubtaskParseError (truncated, not JSON, no "tasks" list) otherwise."""
    if not isinstance(text, str) or not text.strip():
        raise SubtaskParseError("the answer is empty")
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    decoder = json.JSONDecoder()
    first_error: str | None = None
    found_json_without_tasks: object = None
    for cand in candidates:
        s = cand.strip()
        try:
            obj = json.loads(s)
            tasks = _tasks_of(obj)
            if tasks is not None:
                return tasks
            found_json_without_tasks = obj
            continue
        except json.JSONDecodeError as e:
            first_error = first_error or f"{e.msg}, char {e.pos}"
        # JSON embedded in prose: try every '{' / '[' as a start, keep the first that decodes to tasks.
        for m in re.finditer(r"[\{\[]", s):
            try:
                obj, _end = decoder.raw_decode(s, m.start())
            except json.JSONDecodeError:
                continue
            tasks = _tasks_of(obj)
            if tasks is not None:
                return tasks
            if isinstance(obj, dict):
                found_json_without_tasks = obj
    if text.count("{") > text.count("}") or text.count("[") > text.count("]"):
        raise SubtaskParseError(f"the answer is truncated JSON ({first_error}): '{_excerpt(text)}'")
    if isinstance(found_json_without_tasks, dict):
        keys = ", ".join(map(str, found_json_without_tasks)) or "none"
        raise SubtaskParseError(f"the answer's JSON has no 'tasks' list (keys: {keys})")
    raise SubtaskParseError(f"the answer is not JSON ({first_error}): '{_excerpt(text)}'")
