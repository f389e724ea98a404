"""`atomvla record` and `atomvla teleop`: demonstrations from an operator (keyboard, gamepad, SpaceMouse)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from atomvla_core.cli.errors import UserError

from . import require_ros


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
    require_ros("record")
    from atomvla_ros.tools.record import record_command

    try:
        code = record_command(
            out, instruction, notes=notes, operator=operator, node_name=node_name, attach_only=attach_only
        )
    except (ValueError, RuntimeError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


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

    require_ros("teleop")
    from atomvla_ros.tools.teleop import teleop_command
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
