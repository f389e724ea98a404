"""`atomvla viz`: the Foxglove WebSocket server, fed by an MCAP replay or the live ROS graph."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Optional

import typer

from atomvla_core.cli.errors import UserError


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
    try:
        code = viz_command(file, host=host, port=port, speed=speed, loop=loop)
    except (ValueError, RuntimeError, OSError) as e:
        raise UserError(str(e)) from None
    raise typer.Exit(code)


def _check_host(host: str) -> bool:
    """True for a loopback address; ValueError for something that is no address."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        raise ValueError(
            f"--host {host!r}: give an IP address (127.0.0.1 by default, 0.0.0.0 for every interface)"
        ) from None


def viz_command(
    file: Path | None, host: str = "127.0.0.1", port: int = 8765, speed: float = 1.0, loop: bool = False
) -> int:
    import foxglove
    from rich.console import Console

    from atomvla_core.viz.foxglove_bridge import VizBridge, layout_path, urdf_asset_handler
    from atomvla_core.viz.mcap_replay import replay_mcap

    console = Console()
    if file is not None and not Path(file).is_file():
        raise ValueError(f"{file}: no such MCAP file")
    if not _check_host(host):
        console.print(f"[yellow]warning: serving on {host}: anyone who reaches this machine can watch the robot[/]")
    server = foxglove.start_server(name="AtomVLA", host=host, port=port, asset_handler=urdf_asset_handler)
    bridge = VizBridge()
    console.print(
        f"Foxglove: open a connection to ws://{host}:{server.port} (Foxglove WebSocket) and import the layout {layout_path()}"
    )
    try:
        if file is not None:
            while True:
                n = replay_mcap(file, bridge, speed=speed)
                console.print(f"replayed {n} messages of {file}")
                if not loop:
                    break
        else:
            _live(bridge, console)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        shown = ", ".join(f"{k} {v}" for k, v in sorted(bridge.counts.items())) or "nothing"
        console.print(f"shown: {shown}")
        if bridge.dropped:
            console.print(
                "[yellow]dropped: " + ", ".join(f"{k} {v}" for k, v in sorted(bridge.dropped.items())) + "[/]"
            )
    return 0


def _live(bridge, console) -> None:
    import os

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # loopback unless told otherwise
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

        from atomvla_ros.viz_node import VizNode
    except ImportError as e:
        raise RuntimeError(f"the live view needs rclpy and atomvla_ros (the project's .venv has them): {e}") from None
    rclpy.init(args=None)
    node = VizNode(bridge)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    console.print("showing the running stack (Ctrl-C to stop)")
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for what, n in sorted(node.errors.items()):
            bridge.dropped[f"live {what}"] = n
        node.destroy_node()
        rclpy.try_shutdown()
