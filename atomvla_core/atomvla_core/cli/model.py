"""`atomvla model info`: parameter counts and memory of a config or checkpoint (atomvla_core.model)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .root import GROUPS, UserError

model_app = GROUPS["model"]


@model_app.command("info")
def model_info_cmd(
    config: Optional[str] = typer.Option(None, help="Registered policy config: tiny | demo | qwen3vl-4b."),
    checkpoint: Optional[Path] = typer.Option(None, help="Policy checkpoint directory."),
) -> None:
    """Parameter counts per module and memory figures (the model is built on the meta device)."""
    from atomvla_core.model.checkpoint import CheckpointError
    from atomvla_core.model.info import describe

    try:
        lines = describe(config, checkpoint)
    except (ValueError, FileNotFoundError, CheckpointError) as e:
        raise UserError(str(e)) from None
    typer.echo("\n".join(lines))
