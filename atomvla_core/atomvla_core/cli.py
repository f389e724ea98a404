"""The `atomvla` command.

This file only declares the command tree and parses options; each command calls one function
of its area (sim, data, train, ...). Keep imports of heavy modules (torch, mujoco, transformers)
inside the command functions so `atomvla --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(
    help="AtomVLA: subtask-aware VLA for the Galaxea R1 Lite. Every subcommand has --help.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
run_app = typer.Typer(
    help="Run the full stack (shim or robot + cameras + policy + monitor + streamer).", no_args_is_help=True
)
sim_app = typer.Typer(help="MuJoCo simulation: scripted demonstrations.", no_args_is_help=True)
bag_app = typer.Typer(help="MCAP bags: info, crash recovery, replay into the ROS graph.", no_args_is_help=True)
dataset_app = typer.Typer(help="LeRobot v3 datasets.", no_args_is_help=True)
train_app = typer.Typer(help="Training: SFT, world model, GRPO.", no_args_is_help=True)
eval_app = typer.Typer(
    help="Offline evaluation on bags and closed-loop evaluation in simulation.", no_args_is_help=True
)
model_app = typer.Typer(help="Policy model inspection.", no_args_is_help=True)
for _name, _sub in (
    ("run", run_app),
    ("sim", sim_app),
    ("bag", bag_app),
    ("dataset", dataset_app),
    ("train", train_app),
    ("eval", eval_app),
    ("model", model_app),
):
    app.add_typer(_sub, name=_name)


class UserError(Exception):
    """A mistake in the user's input: printed as one clear line, no traceback."""


@app.command()
def version() -> None:
    """Print the package version."""
    from importlib.metadata import version as _v

    typer.echo(f"atomvla_core {_v('atomvla_core')}")


# ---- commands of each area are added below this line (one block per area) ----

# ---- runtime: the full stack in simulation (atomvla_ros.launcher) ----
from atomvla_core.eval.commands import default_checkpoint  # noqa: E402 (cheap: no torch)

DEMO_CHECKPOINT = default_checkpoint()


@run_app.command("sim")
def run_sim_cmd(
    checkpoint: Path = typer.Option(
        DEMO_CHECKPOINT,
        help="Policy checkpoint directory (default: the project's demo checkpoint, trained on its own scripted sim demos).",
    ),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    seed: int = typer.Option(1000, help="Seed of the task layout (>= 1000: held out from training)."),
    perturbation: str = typer.Option("none", help="none | position | distractor | height | paraphrase | all"),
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
    try:
        from atomvla_ros.launcher import SimRunConfig, run_sim
    except ImportError as e:
        raise UserError(f"the ROS runtime needs rclpy (the project's .venv has it): {e}") from e
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    summary = run_sim(
        SimRunConfig(
            checkpoint=str(checkpoint),
            task=task,
            seed=seed,
            perturbation=perturbation,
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
    try:
        from atomvla_ros.launcher import RobotRunConfig, _checkpoint_inputs, run_robot
        from atomvla_ros.preflight import run_preflight
    except ImportError as e:
        raise UserError(f"the ROS runtime needs rclpy (the project's .venv has it): {e}") from e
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


# ---- sim: MuJoCo scene, tasks, perturbations (atomvla_core.sim) ----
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


# ---- subtasks: annotation (atomvla_core.subtasks) ----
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
    """Segment episodes into 2-5 atomic subtasks (method.md). The LLM key is read from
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


# ---- data: recording, MCAP bags, LeRobot datasets (atomvla_core.data, atomvla_ros.record_cli) ----
@app.command()
def record(
    out: Path = typer.Option(..., "--out", help="Folder for the episode files (one .mcap per episode)."),
    instruction: str = typer.Option(
        ..., "--instruction", help="The task the operator demonstrates, e.g. 'put the red cube into the bowl'."
    ),
    notes: str = typer.Option("", help="Operator notes stored in every episode's metadata."),
    operator: str = typer.Option("", help="Operator name stored in the metadata."),
    node_name: str = typer.Option("recorder_node", help="Recorder node to attach to, or to start if none runs."),
    attach_only: bool = typer.Option(False, help="Fail instead of starting a recorder when none is running."),
) -> None:
    """Record teleop demonstrations: s start, space/enter stop (success), f stop (failure),
    d discard, q quit. Starts atomvla_ros.recorder_node or attaches to a running one."""
    try:
        from atomvla_ros.record_cli import record_command
    except ImportError as e:
        raise UserError(
            f"`atomvla record` needs ROS 2 Jazzy (rclpy) and the atomvla_ros package ({e}). "
            "Install them with `pip install -r requirements.txt` in the venv, or source a ROS 2 Jazzy workspace."
        ) from None
    try:
        code = record_command(
            out, instruction, notes=notes, operator=operator, node_name=node_name, attach_only=attach_only
        )
    except (ValueError, RuntimeError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


@app.command()
def teleop(
    device: str = typer.Option(
        "keyboard",
        help="keyboard (a plain terminal; over SSH too) | gamepad (evdev: sticks move, buttons as in atomvla_core/teleop/gamepad.py) | spacemouse (pyspacemouse/HID: the cap is the hand's twist); the keyboard keys work with either.",
    ),
    gamepad_path: Optional[str] = typer.Option(
        None, help="--device gamepad: /dev/input/eventN (default: the first gamepad found)."
    ),
    arm: str = typer.Option("left", help="The arm the keys move first (tab / a switches)."),
    sim: bool = typer.Option(False, help="Start the MuJoCo shim (sim_robot_node) here and drive it."),
    task: str = typer.Option("cube_to_bowl", help="--sim: the task whose layout the shim loads."),
    seed: int = typer.Option(0, help="--sim: layout seed (demos for training use seeds < 1000)."),
    record: Optional[Path] = typer.Option(
        None, help="Record episodes to this folder (starts or attaches to recorder_node; keys as `atomvla record`)."
    ),
    instruction: str = typer.Option("", help="With --record: the task every episode is labelled with."),
    speed: float = typer.Option(0.06, help="Hand speed at speed scale 1 (m/s); -/= change the scale."),
    rate: float = typer.Option(50.0, help="Command rate (Hz) on the vendor command topics."),
    log_dir: Optional[Path] = typer.Option(
        None, help="Logs of the processes started here (default: --record or runs/teleop)."
    ),
) -> None:
    """Cartesian jogging of the hands through the project's IK, publishing the vendor command topics
    (what the robot's own teleop publishes), inside the joint limits, a workspace box and half the
    joint speed/acceleration limits. Keys: i/k x, j/l y, u/o z, U/O roll, I/K pitch, J/L yaw,
    g gripper, tab arm, -/= speed, h home; with --record s start, space stop (success), f stop
    (failure), d discard, q quit. Loopback-only discovery unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise."""
    import os

    try:
        from atomvla_ros.teleop_cli import teleop_command
    except ImportError as e:
        raise UserError(
            f"`atomvla teleop` needs rclpy and the atomvla_ros package (the project's .venv has them): {e}"
        ) from None
    from atomvla_core.teleop import JogConfig

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        config = JogConfig(rate_hz=rate, linear_speed=speed)
        if arm not in ("left", "right"):
            raise ValueError(f"--arm {arm!r}: left or right")
        code = teleop_command(
            device=device,
            arm=arm,  # type: ignore[arg-type]  # checked above
            sim=sim,
            task=task,
            seed=seed,
            record=record,
            instruction=instruction,
            config=config,
            log_dir=log_dir,
            gamepad_path=gamepad_path,
        )
    except (ValueError, RuntimeError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


@app.command()
def viz(
    file: Optional[Path] = typer.Argument(
        None, help="A recorded MCAP episode to replay; none: the running stack, live."
    ),
    host: str = typer.Option(
        "127.0.0.1",
        help="Address the Foxglove WebSocket server binds (loopback by default; 0.0.0.0 opens it to the network).",
    ),
    port: int = typer.Option(8765, help="Port of the WebSocket server."),
    speed: float = typer.Option(1.0, help="MCAP replay: x recorded time (0: as fast as possible)."),
    loop: bool = typer.Option(False, help="MCAP replay: start over at the end."),
) -> None:
    """Foxglove live view: cameras, joint feedback vs commands, the current action chunk ahead of
    time, the subtask, /diagnostics and the robot model (URDF), from the running stack or an MCAP.
    In Foxglove: Open connection -> Foxglove WebSocket -> ws://HOST:PORT, then import the layout
    docs/foxglove/atomvla_layout.json (docs/foxglove/README.md)."""
    from atomvla_core.viz.commands import viz_command

    try:
        code = viz_command(file, host=host, port=port, speed=speed, loop=loop)
    except (ValueError, RuntimeError, OSError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


@bag_app.command("info")
def bag_info(files: list[Path] = typer.Argument(..., help="MCAP files.")) -> None:
    """Topics, types, message counts, rates, duration, QoS and episode metadata (damaged files too)."""
    from atomvla_core.data.commands import bag_info_command

    raise typer.Exit(bag_info_command(files))


@bag_app.command("recover")
def bag_recover(
    file: Path = typer.Argument(..., help="A damaged MCAP (e.g. the recorder was killed)."),
    out: Optional[Path] = typer.Option(None, help="Repaired copy (default <name>.recovered.mcap)."),
    overwrite: bool = typer.Option(False, help="Replace an existing output file."),
) -> None:
    """Salvage every complete chunk into a valid, indexed MCAP; print what was lost."""
    from atomvla_core.data.commands import bag_recover_command
    from atomvla_core.data.mcap_reader import BagError

    try:
        code = bag_recover_command(file, out, overwrite)
    except BagError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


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
    from atomvla_core.data.commands import dataset_export_command

    try:
        code = dataset_export_command(
            directory,
            out,
            fps,
            cameras,
            image_size,
            codec,
            crf,
            stamp_source,
            max_gap,
            include_failures,
            strict,
            overwrite,
        )
    except ValueError as e:  # DatasetError, ExtractionError, BagError, bad options
        raise UserError(str(e)) from None
    raise typer.Exit(code)


# ---- sim: scripted-expert demonstrations (atomvla_core.sim.collect) ----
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
    from atomvla_core.sim.collect import CollectConfig, collect_command, parse_image_size

    try:
        cfg = CollectConfig(
            perturbation=perturbation,
            image_size=parse_image_size(image_size),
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


# ---- world model + GRPO: Stage II (atomvla_core.world_model, atomvla_core.train.world_model/grpo) ----
@train_app.command("plan")
def train_plan_cmd(
    config: str = typer.Option("qwen3vl-4b", help="Registered policy config: tiny | demo | qwen3vl-4b."),
    batch: int = typer.Option(8, min=1, help="Micro-batch per GPU."),
    gpus: str = typer.Option("1,8,16", help="Comma-separated GPU counts to plan for."),
    gpu_gb: float = typer.Option(80.0, help="GPU memory in GB for the 'fits' column (90 % usable)."),
    no_checkpointing: bool = typer.Option(
        False, "--with-no-checkpointing", help="Also list the rows without activation checkpointing."
    ),
) -> None:
    """Memory per GPU of SFT, DDP vs FSDP2, computed from the meta-device model (parameters, gradients,
    AdamW, FSDP units in flight, activations measured from one layer of each stack): a Markdown table.
    The rules and what is not counted: atomvla_core/train/memory_plan.py."""
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.train.memory_plan import markdown, plan

    try:
        counts = [int(g) for g in gpus.split(",") if g.strip()]
        if not counts or min(counts) < 1:
            raise ValueError
    except ValueError:
        raise UserError(f"--gpus {gpus!r}: expected positive integers like 1,8,16") from None
    try:
        cfg = get_policy_config(config)
    except (KeyError, ValueError) as e:
        raise UserError(str(e)) from None
    rows, facts = plan(cfg, batch, counts, (False, True) if no_checkpointing else (True,))
    typer.echo(markdown(config, rows, facts, gpu_gb), nl=False)


@train_app.command("world-model")
def train_world_model_cmd(
    config: str = typer.Option("tiny", help="World-model config: tiny | vitl-256."),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset directory."),
    synthetic: bool = typer.Option(False, help="Train on generated episodes whose images depend on the state."),
    steps: int = typer.Option(1000, help="Optimiser steps."),
    out: Path = typer.Option(
        ..., help="Checkpoint directory to write (config.json, model.safetensors, metrics.jsonl)."
    ),
    episodes: int = typer.Option(48, help="With --synthetic: how many episodes to generate."),
    horizon: Optional[int] = typer.Option(None, help="Chunk length N (must equal the policy's chunk size)."),
    num_blocks: Optional[int] = typer.Option(None, help="Time blocks the chunk is split into (divides N)."),
    cameras: Optional[str] = typer.Option(None, help="Cameras the encoder sees, comma-separated (default: head)."),
    encoder_dir: Optional[str] = typer.Option(
        None, help="Local V-JEPA2 directory (safetensors); default: the config's."
    ),
    batch_size: Optional[int] = typer.Option(None, help="Samples per step."),
    lr: Optional[float] = typer.Option(None, help="Peak AdamW learning rate."),
    cache_dir: Optional[str] = typer.Option(None, help="Directory for cached V-JEPA2 encodings (safetensors)."),
    device: Optional[str] = typer.Option(None, help="torch device (cpu, cuda)."),
    seed: Optional[int] = typer.Option(None, help="Random seed."),
) -> None:
    """Train the action-conditioned latent world model (frozen V-JEPA2 + V-JEPA 2-AC predictor)."""
    from atomvla_core.train.world_model import run_world_model_training

    try:
        final = run_world_model_training(
            config,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            horizon=horizon,
            num_blocks=num_blocks,
            cameras=tuple(cameras.split(",")) if cameras else None,
            encoder_dir=encoder_dir,
            batch_size=batch_size,
            lr=lr,
            cache_dir=cache_dir,
            device=device,
            seed=seed,
        )
    except (ValueError, FileNotFoundError, KeyError) as e:
        raise UserError(str(e)) from None
    typer.echo(
        f"world model -> {out}: val L1 {final['val_l1_final']:.4f} (copy baseline {final['val_l1_copy_baseline']:.4f}), "
        f"ranking accuracy {final['ranking_acc']:.3f} (latent terms only {final['ranking_acc_latent']:.3f}, chance 0.5)"
    )


@train_app.command("grpo")
def train_grpo_cmd(
    init: Path = typer.Option(..., help="SFT policy checkpoint to start from (and pi_ref)."),
    world_model: Path = typer.Option(..., help="World-model checkpoint (atomvla train world-model)."),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset whose frames are the GRPO states."),
    synthetic: bool = typer.Option(False, help="Use generated episodes (the world model's synthetic task)."),
    steps: int = typer.Option(100, help="GRPO updates."),
    out: Path = typer.Option(..., help="Policy checkpoint directory to write."),
    episodes: int = typer.Option(8, help="With --synthetic: how many episodes to generate."),
    states_per_step: Optional[int] = typer.Option(None, help="States per update and process (default 4)."),
    candidates: Optional[int] = typer.Option(None, help="K candidate chunks per state (default 10)."),
    noise_level: Optional[float] = typer.Option(None, help="Flow-SDE noise level a (default 0.7)."),
    kl_weight: Optional[float] = typer.Option(None, help="lambda of the KL to the SFT head (default 0.01)."),
    lr: Optional[float] = typer.Option(None, help="AdamW learning rate of the action head (default 1e-5)."),
    flow_steps: Optional[int] = typer.Option(None, help="Denoising steps (default: the policy's)."),
    state_stride: Optional[int] = typer.Option(None, help="Use every n-th frame as a state (default 1)."),
    lambda_sub: Optional[float] = typer.Option(None, help="Reward weight of E_sub (default 0.3)."),
    lambda_goal: Optional[float] = typer.Option(None, help="Reward weight of E_goal (default 0.4)."),
    alpha: Optional[float] = typer.Option(None, help="Reward weight of the expert deviation D (default 0.3)."),
    device: Optional[str] = typer.Option(None, help="torch device (auto, cpu, cuda)."),
    seed: Optional[int] = typer.Option(None, help="Random seed."),
    save_every: Optional[int] = typer.Option(
        None, min=0, help="Checkpoint (with a resumable train state) every N steps (default 0: at the end only)."
    ),
    latent_cache: Optional[str] = typer.Option(
        None,
        help="Directory of cached V-JEPA2 encodings (the world model's --cache-dir): frames encoded once, reused; "
        "keyed by encoder fingerprint, so another encoder never reads them.",
    ),
    resume: bool = typer.Option(
        False,
        help="Continue the GRPO run saved in --out up to --steps (same --init, --world-model and options; "
        "an interrupted-and-resumed run equals an uninterrupted one).",
    ),
) -> None:
    """Offline GRPO of the action head against the world model's subgoal reward (torchrun for DDP)."""
    from atomvla_core.train.grpo import run_grpo_training

    try:
        res = run_grpo_training(
            init,
            world_model,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            states_per_step=states_per_step,
            num_candidates=candidates,
            noise_level=noise_level,
            kl_weight=kl_weight,
            lr=lr,
            num_flow_steps=flow_steps,
            state_stride=state_stride,
            lambda_sub=lambda_sub,
            lambda_goal=lambda_goal,
            alpha=alpha,
            device=device,
            seed=seed,
            save_every=save_every,
            latent_cache=latent_cache,
            resume=resume,
        )
    except (ValueError, FileNotFoundError, KeyError) as e:
        raise UserError(str(e)) from None
    if res.checkpoint is not None and res.history:
        first, last = res.history[0], res.history[-1]
        typer.echo(
            f"grpo -> {res.checkpoint}: mean reward {first['reward_mean']:.4f} -> {last['reward_mean']:.4f}, "
            f"KL {last['kl']:.4g}"
        )


# ---- model + SFT: the policy (atomvla_core.model, atomvla_core.train.sft) ----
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


@train_app.command("sft")
def train_sft_cmd(
    config: str = typer.Option(
        "tiny",
        help="Policy config: tiny (toy widths, 3 views at 64x64) | demo (the demo checkpoint's: head view 96x160) | qwen3vl-4b.",
    ),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset directory (atomvla dataset export)."),
    synthetic: bool = typer.Option(False, help="Train on generated episodes (a pick-and-place toy task)."),
    steps: int = typer.Option(..., min=1, help="Total optimizer steps (with --resume: continue up to this)."),
    out: Path = typer.Option(..., help="Checkpoint directory to write (and to resume from)."),
    batch_size: int = typer.Option(8, min=1, help="Samples per process (per GPU) and step."),
    lr: float = typer.Option(5e-4, help="AdamW learning rate."),
    schedule: str = typer.Option("constant", help="lr after warm-up: constant | cosine."),
    warmup: int = typer.Option(0, min=0, help="Linear warm-up steps."),
    repeats: int = typer.Option(4, min=1, help="Repeated diffusion steps: (tau, eps) draws per sample."),
    grad_clip: float = typer.Option(1.0, min=0.0, help="Max gradient norm (0: off)."),
    weights: Optional[Path] = typer.Option(
        None, help="Local Qwen3-VL weights directory (safetensors + tokenizer); none: random init."
    ),
    train_backbone: Optional[bool] = typer.Option(
        None, "--train-backbone/--freeze-backbone", help="Default: the config's (trainable)."
    ),
    input_mode: Optional[str] = typer.Option(None, help="image_only | instruction | instruction_subtask (default)."),
    chunk_size: Optional[int] = typer.Option(None, min=1, help="Action horizon N (default: the config's, 10)."),
    context_positions: Optional[int] = typer.Option(
        None,
        min=0,
        help="Learned position embeddings on the first N context tokens of the head (default: the config's; 0: none).",
    ),
    mixed_precision: str = typer.Option("auto", help="auto (bf16 on CUDA, off on CPU) | bf16 | off."),
    strategy: str = typer.Option(
        "ddp",
        help="Under torchrun: ddp (replicate the model) | fsdp (FSDP2: shard parameters, gradients and optimizer "
        "state per backbone layer and DiT block; bf16 parameters with fp32 gradient reduction when mixed precision "
        "is on; not resumable yet).",
    ),
    device: str = typer.Option("auto", help="auto | cpu | cuda (under torchrun each rank takes its LOCAL_RANK GPU)."),
    save_every: int = typer.Option(0, min=0, help="Checkpoint every N steps (0: at the end only)."),
    log_every: int = typer.Option(1, min=1, help="Metrics (metrics.jsonl) every N steps."),
    seed: int = typer.Option(0, help="Seed of init, data order and noise."),
    workers: int = typer.Option(0, min=0, help="DataLoader worker processes."),
    stream: bool = typer.Option(
        False,
        help="Keep only states/actions in memory and decode each sample's frames from the dataset's mp4s in the "
        "DataLoader workers (for datasets larger than RAM; use with --workers N; benchmarks/dataloader.py).",
    ),
    prefetch: int = typer.Option(2, min=1, help="Batches each DataLoader worker prepares ahead."),
    gradient_checkpointing: bool = typer.Option(
        False, help="Recompute backbone activations in backward (less memory)."
    ),
    state_noise: float = typer.Option(
        0.0,
        min=0.0,
        help="Std of noise on the normalised proprioceptive state in training (against copying one's own motion).",
    ),
    state_dropout: float = typer.Option(
        0.0,
        min=0.0,
        max=0.99,
        help="Probability that a training sample's state is zeroed (the head must read the pose from the images).",
    ),
    action_mode: Optional[str] = typer.Option(
        None,
        help="What the head predicts: absolute (joint targets) | delta (arm targets relative to the chunk's state; "
        "the runtime adds the measured state back). Default: the config's (absolute).",
    ),
    object_loss: float = typer.Option(
        0.0,
        min=0.0,
        help="Weight of the auxiliary object-position loss: a training-only readout of where the bowl and the cube "
        "are on the table, from the head's context (sim demos only: targets from their layouts; 0: off).",
    ),
    object_conditioning: bool = typer.Option(
        False,
        help="Feed the object probe's readout (where it sees the bowl and the cube) into the head's conditioning, "
        "at training and at inference (needs --object-loss > 0; with --init the new input starts at zero).",
    ),
    init: Optional[Path] = typer.Option(
        None, help="Warm start from this checkpoint's weights (a new run; new zero-initialised parameters allowed)."
    ),
    stop_after: int = typer.Option(
        0, min=0, help="Stop and save after this many steps; the lr schedule stays that of --steps (0: run to --steps)."
    ),
    episodes: int = typer.Option(8, min=1, help="With --synthetic: how many episodes."),
    episode_length: int = typer.Option(20, min=8, help="With --synthetic: frames per episode."),
    resume: bool = typer.Option(False, help="Continue the run saved in --out (weights, optimizer, step, RNG)."),
    overwrite: bool = typer.Option(False, help="Start over even if --out already holds a checkpoint."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Supervised flow-matching training of the policy. DDP: torchrun --nproc_per_node G -m atomvla_core.cli train sft ..."""
    import os

    from atomvla_core.model.checkpoint import CheckpointError
    from atomvla_core.train.sft_command import sft_command

    try:
        _, summary = sft_command(
            config,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            synthetic_length=episode_length,
            weights=weights,
            train_backbone=train_backbone,
            input_mode=input_mode,
            chunk_size=chunk_size,
            context_positions=context_positions,
            object_probe=object_loss > 0,
            object_conditioning=object_conditioning,
            action_mode=action_mode,
            resume=resume,
            overwrite=overwrite,
            batch_size=batch_size,
            lr=lr,
            lr_schedule=schedule,
            warmup_steps=warmup,
            diffusion_repeats=repeats,
            grad_clip=grad_clip,
            mixed_precision=mixed_precision,
            strategy=strategy,
            device=device,
            save_every=save_every,
            log_every=log_every,
            seed=seed,
            num_workers=workers,
            prefetch=prefetch,
            stream=stream,
            gradient_checkpointing=gradient_checkpointing,
            progress=progress,
            state_noise=state_noise,
            state_dropout=state_dropout,
            object_loss_weight=object_loss,
            init_from=str(init) if init else None,
            stop_after=stop_after,
        )
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError, CheckpointError) as e:
        raise UserError(str(e)) from None
    if int(os.environ.get("RANK", "0")) == 0:
        typer.echo(summary)


# ---- eval: offline evaluation on bags, closed-loop sim evaluation, bag replay (atomvla_core.eval, atomvla_ros.bag_player) ----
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
    from atomvla_core.eval.commands import eval_bag_command
    from atomvla_core.eval.errors import EvalInputError

    try:
        code = eval_bag_command(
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


@eval_app.command("sim")
def eval_sim_cmd(
    checkpoint: Optional[Path] = typer.Option(
        None,
        "--checkpoint",
        help="Policy checkpoint directory (--policy checkpoint or privileged; default for checkpoint: the project's demo checkpoint, checkpoints/demo).",
    ),
    policy: str = typer.Option(
        "checkpoint",
        help="checkpoint (the VLA at --checkpoint) | oracle (the scripted expert's own plan: the control path's ceiling) | privileged (ground-truth object poses, scripts/train_privileged.py).",
    ),
    allow_train_seeds: bool = typer.Option(
        False, help="Evaluate even on layout seeds the checkpoint records as training data."
    ),
    oracle_chunk_size: int = typer.Option(10, min=1, help="--policy oracle: steps per chunk."),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    episodes: int = typer.Option(
        10, help="Episodes per perturbation (seeds SEED..SEED+N-1, the same under every perturbation)."
    ),
    perturbation: list[str] = typer.Option(
        ["none"],
        "--perturbation",
        help="none | position | distractor | height | paraphrase | all; repeat or comma-separate for several.",
    ),
    out: Path = typer.Option(..., "--out", help="Report folder: metrics.json, index.html, plots/*.png."),
    max_duration: float = typer.Option(30.0, help="Longest episode in sim seconds (ends earlier on success)."),
    seed: int = typer.Option(0, help="Seed of the first episode."),
    policy_rate: float = typer.Option(15.0, help="Policy rate (Hz): chunk step i is t_obs + i / rate."),
    inference_delay: str = typer.Option(
        "measured", help="'measured' (each inference's wall time passes in sim time) or a fixed delay in seconds."
    ),
    camera_size: Optional[str] = typer.Option(
        "320x180",
        help="WIDTHxHEIGHT rendered for every camera (default 320x180: what `sim collect` records the demos at and the ROS shim renders).",
    ),
    num_steps: Optional[int] = typer.Option(None, help="Flow-matching Euler steps (default: the checkpoint's)."),
    samples: Optional[int] = typer.Option(
        None,
        "--samples",
        help="Chunks drawn per inference and averaged (default: the checkpoint's flow.num_samples).",
    ),
    plan_file: Optional[Path] = typer.Option(
        None, help="Subtask plan file for the monitor (default: the instruction templates)."
    ),
    device: str = typer.Option("cpu", help="torch device (cpu, cuda, cuda:N)."),
    threads: int = typer.Option(0, help="CPU threads for torch (0: torch's default)."),
    overwrite: bool = typer.Option(False, help="Replace a report already in --out."),
) -> None:
    """Closed loop in MuJoCo through the robot's control path (scheduler, ChunkStreamer, safety
    envelope, subtask monitor): success rate with a Wilson 95 % interval per perturbation."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the mujoco import
    from atomvla_core.eval.commands import eval_sim_command, parse_camera_size, parse_delay
    from atomvla_core.eval.errors import EvalInputError

    try:
        code = eval_sim_command(
            checkpoint,
            out,
            task=task,
            episodes=episodes,
            perturbations=[p.strip() for e in perturbation for p in e.split(",") if p.strip()],
            policy=policy,
            allow_train_seeds=allow_train_seeds,
            oracle_chunk_size=oracle_chunk_size,
            device=device,
            threads=threads,
            overwrite=overwrite,
            max_duration_s=max_duration,
            seed=seed,
            policy_rate_hz=policy_rate,
            inference_delay_s=parse_delay(inference_delay),
            camera_size=parse_camera_size(camera_size),
            num_steps=num_steps,
            num_samples=samples,
            plan_file=str(plan_file) if plan_file else None,
        )
    except EvalInputError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


def _reexec_loopback_only() -> None:
    """As root, re-run this very command in a loopback-only network namespace (once)."""
    import sys

    from atomvla_core.runtime.netns import reexec_loopback_only

    reexec_loopback_only([sys.executable, "-m", "atomvla_core.cli", *sys.argv[1:]])


@eval_app.command("ros")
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
    max_duration: float = typer.Option(
        30.0, help="Longest episode in sim seconds (ends earlier on success or a latched streamer)."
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

    from atomvla_core.eval.commands import parse_camera_size
    from atomvla_core.eval.errors import EvalInputError

    if not checkpoint.is_dir():
        raise UserError(
            f"checkpoint {checkpoint} not found (train one: atomvla train sft ..., or see README 'Demo checkpoint')"
        )
    try:
        size = parse_camera_size(camera_size)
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
    _reexec_loopback_only()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from atomvla_ros.eval_ros import GraphError, eval_ros_command
    except ImportError as e:
        raise UserError(f"`atomvla eval ros` needs rclpy and atomvla_ros (the project's .venv has them): {e}") from e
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


@bag_app.command("play")
def bag_play_cmd(
    file: Path = typer.Argument(..., help="MCAP file to replay."),
    rate: float = typer.Option(1.0, help="Speed factor (2: twice as fast)."),
    topics: Optional[list[str]] = typer.Option(
        None, "--topics", help="Only these topics (repeat or comma-separate); default all."
    ),
    loop: bool = typer.Option(False, help="Start over at the end, until Ctrl-C."),
    clock: bool = typer.Option(False, help="Publish the bag time on /clock (for nodes with use_sim_time)."),
    clock_hz: float = typer.Option(40.0, help="/clock rate with --clock."),
    start_offset: float = typer.Option(0.0, help="Skip this many seconds of the bag's beginning."),
    delay: float = typer.Option(0.0, help="Wait this many seconds before playing (discovery)."),
    wait_for_subscribers: float = typer.Option(
        0.0, help="Wait up to this many seconds for a subscriber on every topic first."
    ),
    progress: bool = typer.Option(True, help="Progress bar on stderr."),
) -> None:
    """Publish the recorded messages into the live ROS graph with their original timing and QoS
    (like `ros2 bag play`). Uses ROS_DOMAIN_ID; loopback only unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise."""
    import os

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from atomvla_core.eval.errors import EvalInputError

    try:
        from atomvla_ros.bag_player import play_command
    except ImportError as e:
        raise UserError(
            f"`atomvla bag play` needs ROS 2 Jazzy (rclpy, rosgraph_msgs) and the atomvla_ros package ({e}). "
            "Install them with `pip install -r requirements.txt` in the venv, or source a ROS 2 Jazzy workspace."
        ) from None
    try:
        code = play_command(
            file,
            rate=rate,
            topics_=topics,
            loop=loop,
            clock=clock,
            clock_hz=clock_hz,
            start_offset_s=start_offset,
            delay_s=delay,
            wait_for_subscribers_s=wait_for_subscribers,
            progress=progress,
        )
    except EvalInputError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


def main() -> None:
    try:
        app()
    except UserError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
