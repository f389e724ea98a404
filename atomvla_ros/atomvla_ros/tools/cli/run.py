"""`atomvla run sim|robot`: the whole stack, on the MuJoCo shim or on the real R1 Lite."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from atomvla_core.cli.errors import UserError

from . import require_ros
from atomvla_core.paths import demo_checkpoint

DEMO_CHECKPOINT = demo_checkpoint()
run_app = typer.Typer(
    help="Run the full stack (shim or robot + cameras + policy + monitor + streamer).", no_args_is_help=True
)


@run_app.command("sim")
def run_sim_cmd(
    checkpoint: Path = typer.Option(
        DEMO_CHECKPOINT,
        help="Policy checkpoint directory (default: the project's demo checkpoint, trained on its own scripted sim demos).",
    ),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    seed: int = typer.Option(1000, help="Seed of the task layout (>= 1000: held out from training)."),
    perturbation: str = typer.Option("none", help="none | position | distractor | height | paraphrase | all"),
    instruction: Optional[str] = typer.Option(
        None, help="Tell the robot in your own words (default: the task's instruction for the layout)."
    ),
    duration: float = typer.Option(
        60.0, help="Wall-clock limit in seconds; the run also ends shortly after task success."
    ),
    episodes: int = typer.Option(
        1,
        help="More than 1: that many episodes (seeds SEED..) through `atomvla eval ros` (graph started once, reset between; no recording); the report goes to --record DIR.",
    ),
    record: Path | None = typer.Option(
        None, help="Record the episode (vendor topics + instruction) to an MCAP in this directory."
    ),
    device: str = typer.Option("cpu", help="Policy device: cpu | cuda."),
    real_time_factor: float = typer.Option(1.0, help="Sim seconds per wall second."),
    sim_time: bool = typer.Option(
        True,
        "--sim-time/--wall-time",
        help="Every node on the shim's /clock (use_sim_time): a machine too slow for real time slows the world, "
        "so inference latency costs what it would on a machine that keeps up; --wall-time: the wall clock.",
    ),
    log_dir: Path | None = typer.Option(None, help="Write every node's output to <log_dir>/<node>.log."),
    all_cameras: Optional[bool] = typer.Option(
        None,
        "--all-cameras/--policy-cameras",
        help="Render every sim camera, or only those the policy reads (default: every camera when recording, so "
        "the MCAP has all views; on a small CPU the extra views slow the policy).",
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show the nodes' output on the terminal."),
) -> None:
    """Start shim + camera + policy + subtask monitor + streamer (+ recorder), loopback-only,
    honouring ROS_DOMAIN_ID; Ctrl-C shuts everything down; prints a summary."""
    import os

    if not checkpoint.is_dir():
        raise UserError(
            f"checkpoint {checkpoint} not found (train one: atomvla train sft ..., or see README 'Demo checkpoint')"
        )
    if episodes > 1:
        if record is None:
            raise UserError(
                "--episodes > 1 runs `atomvla eval ros`: give --record DIR for its report (metrics.json, index.html)"
            )
        from .eval import eval_ros_cmd

        eval_ros_cmd(
            episodes=episodes,
            seed=seed,
            out=record,
            checkpoint=checkpoint,
            task=task,
            perturbation=[perturbation],
            max_duration=30.0,
            camera_size="320x180",
            real_time_factor=real_time_factor,
            sim_time=sim_time,
            device=device,
            log_dir=log_dir,
            overwrite=False,
        )
    require_ros("run sim")
    from atomvla_ros.tools.launcher import SimRunConfig, run_sim

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    summary = run_sim(
        SimRunConfig(
            checkpoint=str(checkpoint),
            task=task,
            seed=seed,
            perturbation=perturbation,
            instruction=instruction,
            duration=duration,
            record=str(record) if record else None,
            device=device,
            real_time_factor=real_time_factor,
            sim_time=sim_time,
            log_dir=str(log_dir) if log_dir else None,
            render_unused_cameras=all_cameras,
            quiet=not verbose,
        )
    )
    typer.echo("\n".join(["", "=== AtomVLA sim run ==="] + summary.lines()))


@run_app.command("robot")
def run_robot_cmd(
    instruction: str = typer.Option(..., help="The task for the policy, e.g. 'put the red cube into the bowl'."),
    checkpoint: Path = typer.Option(DEMO_CHECKPOINT, help="Policy checkpoint directory."),
    shadow: bool = typer.Option(
        True,
        "--shadow/--live",
        help="--shadow (default): the streamer publishes its commands under /atomvla/shadow/... and nothing on the "
        "vendor command topics, so you can watch what the policy would do; --live arms it: the robot moves.",
    ),
    duration: Optional[float] = typer.Option(None, help="Stop after this many seconds (default: run until Ctrl-C)."),
    device: str = typer.Option("cpu", help="Policy device: cpu | cuda."),
    window: float = typer.Option(3.0, min=0.5, help="Seconds the preflight listens to the robot."),
    require_estop: bool = typer.Option(
        True,
        "--require-estop/--no-estop-check",
        help="Preflight: require a publisher on /atomvla/estop (the operator's stop). Skip only on a bench setup.",
    ),
    preflight_only: bool = typer.Option(False, help="Run the preflight, print it and exit (0: passed)."),
    record: Optional[Path] = typer.Option(None, help="Record the run (vendor topics + instruction) to this directory."),
    log_dir: Optional[Path] = typer.Option(None, help="Write every node's output to <log_dir>/<node>.log."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show the nodes' output on the terminal."),
) -> None:
    """The stack on the real R1 Lite (vendor drivers up, no shim): preflight (vendor topics, types and
    rates, joint feedback inside the limits, cameras decoding, e-stop wired, robot and host clocks),
    then camera + policy + subtask monitor + streamer. Nothing starts unless the preflight passes.
    First bring-up: keep --shadow and watch /atomvla/shadow/... (e.g. in Foxglove), then --live.
    Loopback-only discovery unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise; honours ROS_DOMAIN_ID."""
    import dataclasses
    import os

    if not checkpoint.is_dir():
        raise UserError(f"checkpoint {checkpoint} not found")
    require_ros("run robot")
    from atomvla_ros.tools.launcher import RobotRunConfig, _checkpoint_inputs, run_robot
    from atomvla_ros.tools.preflight import run_preflight
    from atomvla_core.runtime.preflight import PreflightConfig

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    _, cameras = _checkpoint_inputs(str(checkpoint))
    report = run_preflight(
        cameras, dataclasses.replace(PreflightConfig(), window_s=window, require_estop=require_estop)
    )
    typer.echo("\n".join(report.lines()))
    if preflight_only or not report.ok:
        raise typer.Exit(0 if report.ok else 1)
    summary = run_robot(
        RobotRunConfig(
            checkpoint=str(checkpoint),
            instruction=instruction,
            shadow=shadow,
            duration=duration,
            device=device,
            record=str(record) if record else None,
            log_dir=str(log_dir) if log_dir else None,
            quiet=not verbose,
        )
    )
    typer.echo("\n".join(["", f"=== AtomVLA robot run ({'shadow' if shadow else 'live'}) ==="] + summary.lines()))
