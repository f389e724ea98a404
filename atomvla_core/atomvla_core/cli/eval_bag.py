"""`atomvla eval bag`: open-loop metrics of a checkpoint on recorded MCAP episodes (atomvla_core.eval)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import typer

from .root import GROUPS, UserError

eval_app = GROUPS["eval"]


@eval_app.command("bag")
def eval_bag_cmd(
    files: list[Path] = typer.Argument(
        ..., help="MCAP episodes (ours, rosbag2's, the rosbags library's); a rosbag2 folder stands for its .mcap files."
    ),
    checkpoint: Path = typer.Option(..., "--checkpoint", help="Policy checkpoint directory."),
    out: Path = typer.Option(..., "--out", help="Report folder: metrics.json, index.html, plots/*.png."),
    fps: float = typer.Option(15.0, help="Policy rate: the bag is resampled to it; chunk step i is frame t + i."),
    stride: int = typer.Option(1, help="Predict a chunk at every STRIDE-th frame (1: every frame)."),
    max_frames: Optional[int] = typer.Option(None, help="Evaluate only the first frames of each bag (quick look)."),
    subtask_source: str = typer.Option(
        "auto",
        help="Subtask the policy gets: auto (annotated <bag>.subtasks.json if present, else the monitor's), annotated, monitor, none.",
    ),
    plan_file: Optional[Path] = typer.Option(
        None, help="Subtask plan file for the monitor replay (default: the instruction templates)."
    ),
    gripper_threshold: float = typer.Option(50.0, help="Gripper counts as open at or above this (0..100)."),
    seed: int = typer.Option(0, help="Policy noise seed (frame t uses SEED + t): reruns give the same numbers."),
    num_steps: Optional[int] = typer.Option(None, help="Flow-matching Euler steps (default: the checkpoint's)."),
    stamp_source: str = typer.Option("header", help="header (acquisition stamps) or log_time (receive time)."),
    max_gap: float = typer.Option(
        0.5, help="Longest camera gap (s) bridged by repeating the last frame (e.g. a corrupt chunk)."
    ),
    device: str = typer.Option("cpu", help="torch device (cpu, cuda, cuda:N)."),
    threads: int = typer.Option(0, help="CPU threads for torch (0: torch's default)."),
    overwrite: bool = typer.Option(False, help="Replace a report already in --out."),
) -> None:
    """Open-loop replay: per-joint MAE/RMSE against horizon step, gripper agreement, chunk-boundary
    smoothness, subtask timeline (annotated vs monitor logic), latency; HTML report with plots."""
    from atomvla_core.eval.errors import EvalInputError

    try:
        code = _eval_bag(
            files,
            checkpoint,
            out,
            device=device,
            threads=threads,
            overwrite=overwrite,
            fps=fps,
            stride=stride,
            max_frames=max_frames,
            subtask_source=subtask_source,
            plan_file=str(plan_file) if plan_file else None,
            gripper_threshold=gripper_threshold,
            seed=seed,
            num_steps=num_steps,
            stamp_source=stamp_source,
            max_gap_s=max_gap,
        )
    except EvalInputError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


def _eval_bag(
    files: Sequence[Path],
    checkpoint: Path,
    out: Path,
    *,
    device: str = "cpu",
    threads: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    **config,
) -> int:
    from rich.console import Console
    from rich.table import Table

    from atomvla_core.eval.bag_eval import BagEvalConfig, evaluate_bags, preflight, resolve_bag_paths
    from atomvla_core.eval.errors import EvalInputError
    from atomvla_core.eval.policies import checkpoint_cameras, load_checkpoint
    from atomvla_core.eval.report import prepare_report_dir, write_bag_report

    cfg = BagEvalConfig(**config)
    paths = resolve_bag_paths(files)
    bad = preflight(paths, checkpoint_cameras(checkpoint))  # fail before loading a large model
    if len(bad) == len(paths):
        raise EvalInputError("; ".join(r for _, r in bad))
    prepare_report_dir(out, overwrite)
    policy = load_checkpoint(checkpoint, device, threads)
    result = evaluate_bags(paths, policy, cfg, progress=progress, checkpoint=str(checkpoint))
    index = write_bag_report(result, out)
    ov = result.overall()
    con = Console(stderr=False)
    t = Table(title=f"eval bag: {len(result.bags)} bag(s), {ov['chunks']} chunks")
    for c in ("bag", "frames", "arm MAE [rad]", "gripper agree", "switch jump [rad]", "notes"):
        t.add_column(c)
    for b in result.bags:
        m = b.errors.summary()
        g = b.gripper.summary()["overall"]
        j = b.smoothness.summary()["arm_jump_rad"]["mean"]
        t.add_row(
            b.path.name,
            str(b.frames),
            f"{m['arm_mae_rad']:.4f}",
            f"{100 * g:.1f} %" if g is not None else "-",
            f"{j:.4f}" if j is not None else "-",
            "damaged: " + b.damage.summary if b.damage else str(len(b.notes) or ""),
        )
    for f, why in result.failures:
        t.add_row(Path(f).name, "-", "-", "-", "-", f"[red]not evaluated: {why}[/red]")
    con.print(t)
    lat = ov["latency"]
    if lat["p50_ms"] is not None:
        con.print(f"latency p50 {lat['p50_ms']:.1f} ms, p90 {lat['p90_ms']:.1f} ms ({lat['count']} calls)")
    con.print(f"report: {index}")
    return 1 if result.failures else 0
