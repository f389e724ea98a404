"""`atomvla eval ros`: closed-loop evaluation over the real ROS graph (the same report as eval sim)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from atomvla_core.cli.errors import UserError

from . import require_ros
from atomvla_core.paths import demo_checkpoint

DEMO_CHECKPOINT = demo_checkpoint()


def _reexec_loopback_only() -> None:
    """As root, re-run this very command in a loopback-only network namespace (once)."""
    import sys

    from atomvla_core.runtime.netns import reexec_loopback_only

    reexec_loopback_only([sys.executable, "-m", "atomvla_core.cli", *sys.argv[1:]])


def eval_ros_cmd(
    episodes: int = typer.Option(..., "--episodes", help="Episodes per perturbation (seeds SEED..SEED+N-1)."),
    seed: int = typer.Option(1000, help="Seed of the first episode (>= 1000: held-out layouts)."),
    out: Path = typer.Option(..., "--out", help="Report folder: metrics.json, index.html, plots/*.png, logs/."),
    checkpoint: Path = typer.Option(
        DEMO_CHECKPOINT, help="Policy checkpoint directory (default: the project's demo checkpoint)."
    ),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    perturbation: list[str] = typer.Option(
        ["none"],
        "--perturbation",
        help="none | position | distractor | height | paraphrase | all; repeat or comma-separate for several.",
    ),
    max_duration: float | None = typer.Option(
        None,
        help="Longest episode in sim seconds (ends earlier on success or a latched streamer). Default: the "
        "task's own, as eval sim (30 s; drawer_tidy 50 s).",
    ),
    camera_size: str = typer.Option(
        "320x180", help="WIDTHxHEIGHT the shim renders every camera at (the policy sees its own size anyway)."
    ),
    real_time_factor: float = typer.Option(1.0, help="Sim seconds per wall second of the shim."),
    sim_time: bool = typer.Option(
        True,
        "--sim-time/--wall-time",
        help="Every node on the shim's /clock (use_sim_time): a machine too slow for real time slows the world, "
        "so inference latency costs what it would on a machine that keeps up; --wall-time: the wall clock.",
    ),
    device: str = typer.Option("cpu", help="Policy device: cpu | cuda."),
    log_dir: Optional[Path] = typer.Option(None, help="Node logs (default: OUT/logs)."),
    allow_train_seeds: bool = typer.Option(
        False, help="Evaluate even on layout seeds the checkpoint records as training data."
    ),
    overwrite: bool = typer.Option(False, help="Replace a report already in --out."),
) -> None:
    """Closed loop over the real ROS graph (shim, camera, policy, subtask monitor, streamer over
    DDS), started once and reset between episodes; same metrics.json/index.html as `eval sim`
    ("runner": "ros"). Loopback-only, in ROS_DOMAIN_ID; as root in its own network namespace."""
    import os

    from atomvla_core.cli.parsing import parse_size
    from atomvla_core.eval.errors import EvalInputError

    if not checkpoint.is_dir():
        raise UserError(
            f"checkpoint {checkpoint} not found (train one: atomvla train sft ..., or see README 'Demo checkpoint')"
        )
    try:
        size = parse_size(camera_size, "--camera-size")
        # the same refusal as eval sim: never score a checkpoint on the layouts it trained on
        from atomvla_core.eval.train_seeds import check_eval_seeds
        from atomvla_core.model.checkpoint import read_training_data

        for w in check_eval_seeds(
            read_training_data(checkpoint),
            range(seed, seed + episodes),
            allow_train_seeds=allow_train_seeds,
            checkpoint=str(checkpoint),
        ):
            typer.echo(f"warning: {w}", err=True)
    except (EvalInputError, ValueError) as e:
        raise UserError(str(e)) from None
    require_ros("eval ros")
    _reexec_loopback_only()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("MUJOCO_GL", "egl")
    from atomvla_ros.tools.eval_ros import GraphError, eval_ros_command

    try:
        code = eval_ros_command(
            checkpoint,
            out,
            overwrite=overwrite,
            device=device,
            log_dir=log_dir,
            task=task,
            episodes=episodes,
            seed=seed,
            perturbations=tuple(p.strip() for e in perturbation for p in e.split(",") if p.strip()),
            max_duration_s=max_duration,
            real_time_factor=real_time_factor,
            sim_time=sim_time,
            camera_size=size,
        )
    except (EvalInputError, GraphError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)
