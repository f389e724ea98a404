"""The ROS command groups of `atomvla`, registered through the `atomvla.cli` entry point
(atomvla_core/cli/plugins.py). Registering imports typer and these thin modules only; rclpy is
imported when a command runs, so `atomvla --help` stays fast and a missing rclpy is one clear line."""

from __future__ import annotations

from collections.abc import Mapping

import typer

# What every ROS command needs before it starts anything (a missing one is one clear line).
ROS_PACKAGES = ("rclpy", "std_msgs.msg", "sensor_msgs.msg", "trajectory_msgs.msg", "diagnostic_msgs.msg")


def require_ros(command: str) -> None:
    """Raise UserError naming what to install when rclpy or the message packages do not import."""
    import importlib

    from atomvla_core.cli.errors import UserError
    from atomvla_core.cli.plugins import ROS_HINT

    for name in ROS_PACKAGES:
        try:
            importlib.import_module(name)
        except ImportError as e:
            raise UserError(f"`atomvla {command}` {ROS_HINT} ({e})") from None


def register(root: typer.Typer, groups: Mapping[str, typer.Typer]) -> None:
    from . import bag, eval, run, teleop, viz

    root.add_typer(run.run_app, name="run")
    groups["eval"].command("ros")(eval.eval_ros_cmd)
    groups["bag"].command("play")(bag.bag_play_cmd)
    root.command("record")(teleop.record)
    root.command("teleop")(teleop.teleop)
    root.command("viz")(viz.viz)
