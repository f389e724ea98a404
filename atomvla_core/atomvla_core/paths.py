"""Paths inside the project's repository that commands use as defaults."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def demo_checkpoint() -> Path:
    """The project's demo checkpoint (checkpoints/demo): what `eval sim` and `run sim` use when no
    --checkpoint is given."""
    return REPO_ROOT / "checkpoints" / "demo"
