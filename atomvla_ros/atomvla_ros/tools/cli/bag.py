"""`atomvla bag play`: replay an MCAP into the live ROS graph (like `ros2 bag play`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from atomvla_core.cli.errors import UserError

from . import require_ros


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

    require_ros("bag play")
    from atomvla_ros.tools.bag_player import play_command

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
