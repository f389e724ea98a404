"""`atomvla viz`: the Foxglove WebSocket server, fed by an MCAP replay or the live ROS graph."""

from __future__ import annotations

import ipaddress
from pathlib import Path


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

    from .foxglove_bridge import VizBridge, layout_path, urdf_asset_handler
    from .mcap_replay import replay_mcap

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
