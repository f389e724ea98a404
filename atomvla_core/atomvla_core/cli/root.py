"""The root of the `atomvla` command: its groups, the user-error type and `main`.

Each group's commands live in a module of their own (cli/sim.py, cli/train.py, ...), a thin layer
that parses options and calls the library. Heavy modules (torch, mujoco, transformers) are
imported inside the command functions, so `atomvla --help` stays fast. The ROS command groups
come from atomvla_ros through an entry point (cli/plugins.py); core never imports it.
"""

from __future__ import annotations

import typer

from .errors import UserError

app = typer.Typer(
    help="AtomVLA: subtask-aware VLA for the Galaxea R1 Lite. Every subcommand has --help.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# The groups core owns; a plugin may add commands to them (atomvla_ros adds `eval ros`, `bag play`).
GROUPS: dict[str, typer.Typer] = {
    "sim": typer.Typer(help="MuJoCo simulation: scripted demonstrations, snapshots.", no_args_is_help=True),
    "bag": typer.Typer(help="MCAP bags: info, crash recovery, replay into the ROS graph.", no_args_is_help=True),
    "dataset": typer.Typer(help="LeRobot v3 datasets.", no_args_is_help=True),
    "train": typer.Typer(help="Training: SFT, world model, GRPO, memory plans.", no_args_is_help=True),
    "eval": typer.Typer(
        help="Offline evaluation on bags and closed-loop evaluation in simulation.", no_args_is_help=True
    ),
    "model": typer.Typer(help="Policy model inspection.", no_args_is_help=True),
    "study": typer.Typer(help="The paper's claims measured: the resumable study pipeline.", no_args_is_help=True),
}
for _name, _group in GROUPS.items():
    app.add_typer(_group, name=_name)


@app.command()
def version() -> None:
    """Print the package version."""
    from importlib.metadata import version as _v

    typer.echo(f"atomvla_core {_v('atomvla_core')}")


_plugins_loaded: dict[str, str] | None = None


def full_app() -> typer.Typer:
    """The app with every plugin's commands (loaded once, on first use: cli/plugins.py)."""
    global _plugins_loaded
    if _plugins_loaded is None:
        from .plugins import load_plugins

        _plugins_loaded = load_plugins(app, GROUPS)
    return app


def plugin_errors() -> dict[str, str]:
    """{entry point: error} of the plugins that failed to load."""
    full_app()
    return dict(_plugins_loaded or {})


def main() -> None:
    try:
        full_app()()
    except UserError as e:
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        raise SystemExit(2) from None
