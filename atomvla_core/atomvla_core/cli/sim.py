"""`atomvla sim snapshot|collect|expert-check`: the MuJoCo scene and its scripted expert (atomvla_core.sim)."""

from __future__ import annotations

from pathlib import Path

import typer

from .root import GROUPS, UserError

sim_app = GROUPS["sim"]


@sim_app.command("snapshot")
def sim_snapshot_cmd(
    out: Path = typer.Option(
        ..., "--out", help="Image file (.png or .jpg): head | wrist_left | wrist_right side by side."
    ),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    seed: int = typer.Option(0, help="Seed of the task layout."),
    perturbation: str = typer.Option("none", help="none | position | distractor | height | paraphrase | all"),
    width: int = typer.Option(640, help="Width of each camera image."),
    height: int = typer.Option(360, help="Height of each camera image."),
    shadows: bool = typer.Option(False, help="Render shadows (slow on a CPU renderer)."),
) -> None:
    """Render the start of an episode from the three robot cameras and list its objects."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from atomvla_core.sim.snapshot import save_snapshot

    try:
        lines = save_snapshot(task, seed, perturbation, out, width=width, height=height, shadows=shadows)
    except ValueError as e:
        raise UserError(str(e)) from None
    typer.echo("\n".join(lines))


@sim_app.command("collect")
def sim_collect(
    task: str = typer.Option(
        "cube_to_bowl",
        help="Sim task (atomvla_core.sim.TASKS): cube_to_bowl[_left|_right], stack_bowls, fruit_into_basket, "
        "open_drawer, drawer_tidy.",
    ),
    episodes: int = typer.Option(..., min=1, help="Episodes to run: seeds SEED..SEED+N-1."),
    out: Path = typer.Option(..., "--out", help="Folder for <task>_seed<S>.mcap + <task>_seed<S>.subtasks.json."),
    seed: int = typer.Option(0, min=0, help="Seed of the first episode (layout, arm)."),
    perturbation: str = typer.Option("none", help="none | position | distractor | height | paraphrase | all."),
    image_size: str = typer.Option("320x180", help="WIDTHxHEIGHT of all three cameras."),
    cameras: str = typer.Option(
        "head,wrist_left,wrist_right",
        help="Cameras recorded (comma-separated; head always): fewer is faster to collect and smaller on disk.",
    ),
    feedback_rate_hz: float = typer.Option(
        100.0, help="Joint feedback rate (sim time); cameras and commands run at the expert's 15 Hz."
    ),
    jpeg_quality: int = typer.Option(85, min=1, max=100, help="JPEG quality of the camera frames."),
    settle_s: float = typer.Option(1.0, min=0.0, help="Hold after the plan before the success check (s)."),
    only_success: bool = typer.Option(
        True, "--only-success/--keep-failures", help="Keep only episodes the sim's success check passes."
    ),
    overwrite: bool = typer.Option(False, help="Replace episodes that already exist in --out."),
    grasp_jitter_m: float = typer.Option(
        0.0, min=0.0, max=0.03, help="Aim the grasp up to this far off the cube's centre (m, table plane, seeded)."
    ),
    grasp_jitter_deg: float = typer.Option(
        0.0, min=0.0, max=45.0, help="... and turned up to this far off its yaw (deg): off-centre and edge grasps."
    ),
) -> None:
    """Scripted pick-and-place demos: one MCAP per episode on the vendor topics (like a teleop
    recording) and the expert's ground-truth subtasks in a sidecar."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the mujoco import
    from atomvla_core.sim.collect import CollectConfig, collect_command

    from .parsing import parse_size

    try:
        size = parse_size(image_size)
        if size is None:
            raise ValueError("--image-size: give WIDTHxHEIGHT, e.g. 320x180")
        cfg = CollectConfig(
            perturbation=perturbation,
            image_size=size,
            cameras=tuple(c.strip() for c in cameras.split(",") if c.strip()),
            feedback_rate_hz=feedback_rate_hz,
            jpeg_quality=jpeg_quality,
            settle_s=settle_s,
            only_success=only_success,
            overwrite=overwrite,
            grasp_jitter_m=grasp_jitter_m,
            grasp_jitter_deg=grasp_jitter_deg,
        )
        code = collect_command(task, episodes, out, seed, cfg)
    except ValueError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


@sim_app.command("expert-check")
def sim_expert_check(
    tasks: str = typer.Option(
        "cube_to_bowl,stack_bowls,fruit_into_basket", help="Comma-separated sim tasks (atomvla_core.sim.TASKS)."
    ),
    episodes: int = typer.Option(100, min=1, help="Episodes per task and perturbation: seeds SEED..SEED+N-1."),
    seed: int = typer.Option(1000, min=0, help="First seed (default: the development range, 1000-4999)."),
    perturbations: str = typer.Option(
        "none,position,height,distractor", help="Comma-separated perturbations, each on the same seeds."
    ),
    out: Path | None = typer.Option(None, "--out", help="JSON with every episode's outcome and each failure's reason."),
) -> None:
    """How often each task's scripted expert succeeds, run as `sim collect` runs it but without
    rendering or recording: success with a Wilson 95 % interval per task and perturbation, and why
    each failure failed."""
    import json

    from atomvla_core.eval.metrics import wilson_interval
    from atomvla_core.sim import get_perturbation, get_task
    from atomvla_core.sim.expert_check import check_expert

    names = [t.strip() for t in tasks.split(",") if t.strip()]
    perts = [p.strip() for p in perturbations.split(",") if p.strip()]
    try:
        for n in names:
            get_task(n)
        for p in perts:
            get_perturbation(p)
    except ValueError as e:
        raise UserError(str(e)) from None
    seeds = range(seed, seed + episodes)
    rows = []
    for n in names:
        for p in perts:
            c = check_expert(n, seeds, p)
            lo, hi = wilson_interval(c.successes, c.n)
            typer.echo(f"{n:<20} {p:<12} {c.successes:>4}/{c.n:<4} [{lo:.3f}, {hi:.3f}]")
            for s, why in c.failures:
                typer.echo(f"    seed {s}: {why}")
            rows.append(c.to_dict())
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({"command": "atomvla sim expert-check", "results": rows}, indent=1) + "\n")
        typer.echo(f"wrote {out}")
