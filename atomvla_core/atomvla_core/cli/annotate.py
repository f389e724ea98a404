"""`atomvla annotate`: split recorded episodes into atomic subtasks (atomvla_core.subtasks)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .root import UserError, app


@app.command()
def annotate(
    directory: Path = typer.Argument(
        ..., help="Folder of <name>.mcap episodes; writes <name>.subtasks.json beside each."
    ),
    annotator: str = typer.Option("heuristic", help="heuristic (offline, gripper events + arm pauses) or llm."),
    base_url: str = typer.Option(
        "https://api.openai.com/v1",
        help="OpenAI-compatible endpoint (e.g. a local vLLM/Ollama: http://127.0.0.1:8000/v1).",
    ),
    model: str = typer.Option("gpt-4o", help="Model name at that endpoint."),
    frames: int = typer.Option(12, min=2, help="Head-camera frames sampled per episode for the LLM."),
    cache_dir: Optional[Path] = typer.Option(None, help="LLM answer cache (default ~/.cache/atomvla/subtasks)."),
    overwrite: bool = typer.Option(False, help="Re-annotate episodes that already have a sidecar."),
) -> None:
    """Segment episodes into 2-5 atomic subtasks (docs/method.md). The LLM key is read from
    ATOMVLA_LLM_API_KEY or OPENAI_API_KEY, never from the command line."""
    from atomvla_core.subtasks.annotate import annotate_command

    try:
        code = annotate_command(
            directory,
            annotator,
            base_url=base_url,
            model=model,
            cache_dir=cache_dir,
            frames=frames,
            overwrite=overwrite,
        )
    except ValueError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)
