"""`atomvla serve`: a checkpoint behind a websocket in openpi's protocol (atomvla_core.serve)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Optional

import typer

from .root import UserError, app


@app.command("serve")
def serve_cmd(
    checkpoint: Optional[Path] = typer.Option(None, help="Policy checkpoint directory (default: checkpoints/demo)."),
    host: str = typer.Option("127.0.0.1", help="Address to bind: loopback unless you mean to serve other hosts."),
    port: int = typer.Option(8000, help="TCP port (0: any free one, printed)."),
    device: str = typer.Option("cpu", help="torch device of the model (cpu, cuda, cuda:1, ...)."),
) -> None:
    """Serve a policy to openpi's client (openpi-client's WebsocketClientPolicy) or ours.

    On connect the server sends its metadata (cameras, state size, action horizon); then each
    msgpack observation gets a dict with `actions` (horizon x 14). Keys: openpi's LIBERO ones
    (observation/image, observation/wrist_image, observation/state, prompt) or the R1 Lite's
    (observation/images/<camera>, observation/state with 14 joints, prompt, optional subtask and
    seed). A malformed request gets a text frame saying what is wrong; the server keeps serving.
    GET /healthz answers 200. Ctrl-C stops it.
    """
    from atomvla_core.model.checkpoint import CheckpointError
    from atomvla_core.paths import demo_checkpoint
    from atomvla_core.serve.server import checkpoint_server

    if not 0 <= port <= 65535:
        raise UserError(f"--port {port}: must be 0..65535")
    logging.basicConfig(level=logging.INFO, format="[serve] %(message)s")
    ckpt = checkpoint or demo_checkpoint()
    try:
        server = checkpoint_server(ckpt, host, port, device)
    except (CheckpointError, FileNotFoundError, ValueError) as e:  # EvalInputError is a ValueError
        raise UserError(str(e)) from None
    m = server.metadata

    def ready(p: int) -> None:
        typer.echo(
            f"[serve] {ckpt}: cameras {m['cameras']}, state {m['state_dim']}, actions "
            f"{m['action_horizon']} x {m['action_dim']}; listening on ws://{host}:{p}",
            err=False,
        )

    try:
        server.serve_forever(ready=ready)
    except OSError as e:
        raise UserError(f"cannot listen on {host}:{port}: {e}") from None
    except KeyboardInterrupt:
        typer.echo(f"[serve] stopped: {dict(server.counts)}")
