"""The data area's `atomvla` commands (bag info, bag recover, dataset export): print and return a code."""

from __future__ import annotations

from pathlib import Path

from .mcap_reader import BagError


def bag_info_command(files: list[Path]) -> int:
    from rich.console import Console

    from .bag_tools import bag_info, render_bag_info

    console = Console()
    code = 0
    for f in files:
        try:
            info = bag_info(f)
        except BagError as e:
            console.print(f"[red]error[/]: {e}")
            code = 2
            continue
        render_bag_info(info, console)
        if info.damage:
            console.print(f"[yellow]damaged file[/]: run `atomvla bag recover {f}` for a repaired copy")
            code = max(code, 1)
    return code


def bag_recover_command(file: Path, out: Path | None, overwrite: bool) -> int:
    from rich.console import Console

    from .bag_tools import recover_bag

    console = Console()
    report = recover_bag(file, out, overwrite=overwrite)
    for i, line in enumerate(report.lines()):
        console.print(("[bold]" if i == 0 else "") + line, highlight=False)
    return 0


def parse_size(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--image-size {text!r}: expected WIDTHxHEIGHT, e.g. 640x360") from None
    if w <= 0 or h <= 0 or w % 2 or h % 2:
        raise ValueError(f"--image-size {text!r}: width and height must be positive and even")
    return w, h


def dataset_export_command(
    src: Path,
    out: Path,
    fps: float,
    cameras: str,
    image_size: str | None,
    codec: str,
    crf: int,
    stamp_source: str,
    max_gap_s: float,
    include_failures: bool,
    strict: bool,
    overwrite: bool,
) -> int:
    from rich.console import Console

    from .export import export_dataset
    from .extract import ExtractionConfig
    from .lerobot import VideoConfig

    cams = tuple(c.strip() for c in cameras.split(",") if c.strip())
    config = ExtractionConfig(
        fps=fps, cameras=cams, image_size=parse_size(image_size), stamp_source=stamp_source, max_gap_fill_s=max_gap_s
    )
    report = export_dataset(
        src,
        out,
        config,
        VideoConfig(codec=codec, crf=crf),
        include_failures=include_failures,
        strict=strict,
        overwrite=overwrite,
    )
    console = Console()
    for i, line in enumerate(report.lines()):
        console.print(("[bold]" if i == 0 else "") + line, highlight=False, markup=False if i else True)
    return 0 if not report.skipped else 1
