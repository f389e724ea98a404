"""The error every `atomvla` command raises for a user's mistake."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input: printed as one clear line, no traceback."""
