"""`atomvla bag info|recover` and `atomvla dataset export` (atomvla_core.data)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .root import GROUPS, UserError

bag_app = GROUPS["bag"]
dataset_app = GROUPS["dataset"]


@bag_app.command("info")
def bag_info(files: list[Path] = typer.Argument(..., help="MCAP files.")) -> None:
    """Topics, types, message counts, rates, duration, QoS and episode metadata (damaged files too)."""
    from rich.console import Console

    from atomvla_core.data.bag_tools import bag_info as read_info
    from atomvla_core.data.bag_tools import render_bag_info
    from atomvla_core.data.mcap_reader import BagError

    console = Console()
    code = 0
    for f in files:
        try:
            info = read_info(f)
        except BagError as e:
            console.print(f"[red]error[/]: {e}")
            code = 2
            continue
        render_bag_info(info, console)
        if info.damage:
            console.print(f"[yellow]damaged file[/]: run `atomvla bag recover {f}` for a repaired copy")
            code = max(code, 1)
    raise typer.Exit(code)


@bag_app.command("recover")
def bag_recover(
    file: Path = typer.Argument(..., help="A damaged MCAP (e.g. the recorder was killed)."),
    out: Optional[Path] = typer.Option(None, help="Repaired copy (default <name>.recovered.mcap)."),
    overwrite: bool = typer.Option(False, help="Replace an existing output file."),
) -> None:
    """Salvage every complete chunk into a valid, indexed MCAP; print what was lost."""
    from rich.console import Console

    from atomvla_core.data.bag_tools import recover_bag
    from atomvla_core.data.mcap_reader import BagError

    try:
        report = recover_bag(file, out, overwrite=overwrite)
    except BagError as e:
        raise UserError(str(e)) from None
    console = Console()
    for i, line in enumerate(report.lines()):
        console.print(("[bold]" if i == 0 else "") + line, highlight=False)


@dataset_app.command("export")
def dataset_export(
    directory: Path = typer.Argument(..., help="Folder of <name>.mcap episodes (+ optional <name>.subtasks.json)."),
    out: Path = typer.Option(..., "--out", help="LeRobot v3 dataset folder to create."),
    fps: float = typer.Option(15.0, help="Policy rate the episodes are resampled to."),
    cameras: str = typer.Option("head,wrist_left,wrist_right", help="Cameras to export (comma-separated)."),
    image_size: Optional[str] = typer.Option(None, help="Resize every camera to WIDTHxHEIGHT (default: as recorded)."),
    codec: str = typer.Option("libx264", help="PyAV video encoder (libx264, libsvtav1, libx265)."),
    crf: int = typer.Option(18, help="Video quality (lower = better, larger)."),
    stamp_source: str = typer.Option("header", help="header (acquisition stamps) or log_time (receive time)."),
    max_gap: float = typer.Option(0.5, help="Longest camera gap (s) bridged by repeating the last frame."),
    include_failures: bool = typer.Option(False, help="Also export episodes whose outcome is failure."),
    strict: bool = typer.Option(False, help="Stop at the first episode that cannot be extracted."),
    overwrite: bool = typer.Option(False, help="Replace an existing dataset folder."),
) -> None:
    """MCAP episodes -> one LeRobot v3 dataset (parquet + mp4), subtasks as per-frame columns."""
    from rich.console import Console

    from atomvla_core.data.export import export_dataset
    from atomvla_core.data.extract import ExtractionConfig
    from atomvla_core.data.lerobot import VideoConfig

    from .parsing import parse_size

    try:
        cams = tuple(c.strip() for c in cameras.split(",") if c.strip())
        config = ExtractionConfig(
            fps=fps,
            cameras=cams,
            image_size=parse_size(image_size, even=True),
            stamp_source=stamp_source,
            max_gap_fill_s=max_gap,
        )
        report = export_dataset(
            directory,
            out,
            config,
            VideoConfig(codec=codec, crf=crf),
            include_failures=include_failures,
            strict=strict,
            overwrite=overwrite,
        )
    except ValueError as e:  # DatasetError, ExtractionError, BagError, bad options
        raise UserError(str(e)) from None
    console = Console()
    for i, line in enumerate(report.lines()):
        console.print(("[bold]" if i == 0 else "") + line, highlight=False, markup=False if i else True)
    raise typer.Exit(0 if not report.skipped else 1)


@dataset_app.command("import-libero")
def dataset_import_libero(
    src: Path = typer.Argument(
        ...,
        help="LIBERO demos: a <task>_demo.hdf5 file or a folder of them (LIBERO's download, or libero.record's "
        "output), or a LeRobot-format LIBERO dataset folder (v2.1 or v3.0).",
    ),
    out: Path = typer.Option(..., "--out", help="LeRobot v3 dataset folder to create (embodiment libero_panda)."),
    crf: int = typer.Option(18, help="Video quality (lower = better, larger)."),
    overwrite: bool = typer.Option(False, help="Replace an existing dataset folder."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    annotator: str = typer.Option(
        "heuristic",
        help="Subtasks: heuristic (the recorder's boundaries, else the gripper-tracker rule of libero/subtasks.py) "
        "or llm (an OpenAI-compatible model reads the agentview frames, as `atomvla annotate`; a demo it "
        "cannot annotate keeps the heuristic's).",
    ),
    base_url: str = typer.Option(
        "https://api.openai.com/v1", help="--annotator llm: OpenAI-compatible endpoint (a local vLLM/Ollama works)."
    ),
    model: str = typer.Option("gpt-4o", help="--annotator llm: model name at that endpoint."),
    frames: int = typer.Option(12, min=2, help="--annotator llm: agentview frames sampled per demo."),
    cache_dir: Optional[Path] = typer.Option(
        None, help="--annotator llm: answer cache (default ~/.cache/atomvla/subtasks)."
    ),
) -> None:
    """LIBERO demos -> one LeRobot v3 dataset for `train sft --config libero`: cameras image and
    wrist_image upright, 8-D state (EEF position, axis-angle, fingers), 7-D OSC_POSE actions (HDF5:
    20 fps; LeRobot sets keep theirs), subtasks from the recorder or the heuristic annotation
    (libero/subtasks.py), or from a language model (--annotator llm; the key from ATOMVLA_LLM_API_KEY or
    OPENAI_API_KEY)."""
    from atomvla_core.data.libero_import import import_libero
    from atomvla_core.subtasks.annotate import make_annotator

    try:
        ann = None
        if annotator != "heuristic":
            ann = make_annotator(
                annotator, base_url=base_url, model=model, cache_dir=cache_dir, frames=frames, camera="image"
            )
        report = import_libero(src, out, overwrite=overwrite, progress=progress, crf=crf, annotator=ann)
    except (ValueError, OSError) as e:  # LiberoImportError, DatasetError, unreadable HDF5, a bad --annotator
        raise UserError(str(e)) from None
    typer.echo(
        f"{report['episodes']} episodes ({report['frames']} frames) from {report['files']} files -> {report['out']}"
    )
    if ann is not None:
        typer.echo(f"{annotator}: {report['annotated']} annotated, {len(report['fallbacks'])} kept the heuristic's")
        for line in report["fallbacks"]:
            typer.echo(f"  {line}")
