"""`atomvla sim snapshot|collect`: the MuJoCo scene and its scripted expert (atomvla_core.sim)."""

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
        "cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS), e.g. cube_to_bowl, cube_to_bowl_left."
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
