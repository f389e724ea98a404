"""Errors of the evaluation area."""

from __future__ import annotations


class EvalInputError(ValueError):
    """A user mistake (missing file, bag without the needed topics, bad option): one clear line,
    saying what was wrong and what to do. The CLI prints it without a traceback."""
