"""`atomvla eval libero` and `atomvla eval libero-pro`: LIBERO's protocol (atomvla_core.libero) in
LIBERO's own interpreter (.venv/libero, `make libero`), the policy behind a websocket server."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Optional

import typer

from .root import GROUPS, UserError

eval_app = GROUPS["eval"]


def libero_python() -> Path:
    from atomvla_core.paths import REPO_ROOT

    return Path(os.environ.get("ATOMVLA_LIBERO_PYTHON", REPO_ROOT / ".venv" / "libero" / "bin" / "python"))


def _harness(suite: str, who: list[str], out: Path, opts: list[str], workers: int = 1) -> None:
    """Run the episodes of one suite in .venv/libero: `workers` harness processes side by side, each
    every workers-th episode (one served policy answers them all; shard 0 shows progress)."""
    from atomvla_core.paths import REPO_ROOT

    py = libero_python()
    if not py.exists():
        raise UserError(f"no LIBERO interpreter at {py}: run `make libero` (or set ATOMVLA_LIBERO_PYTHON)")
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT / "atomvla_core"), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [str(py), "-m", "atomvla_core.libero", "--suite", suite, *who, "--out", str(out), *opts]
    procs = [
        subprocess.Popen([*cmd, "--shard", f"{k}/{workers}", *(["--no-progress"] if k else [])], env=env)
        for k in range(workers)
    ]
    codes = [p.wait() for p in procs]
    rc = next((c for c in codes if c == 2), next((c for c in codes if c != 0), 0))
    if rc == 2:
        raise UserError(f"eval libero {suite}: the harness refused (its message is above)")
    if rc != 0:
        raise UserError(f"eval libero {suite}: the LIBERO harness failed (exit {rc}; its output is above)")


class _Served:
    """The policy the harness talks to: a checkpoint served here on a free loopback port, or --server."""

    def __init__(self, checkpoint: Optional[Path], server: Optional[str], device: str, policy: str = "") -> None:
        if sum(x is not None and x != "" for x in (checkpoint, server, policy)) != 1:
            raise UserError("give one of --checkpoint CKPT (served here), --server ws://HOST:PORT or --policy expert")
        self.server = None
        if policy:
            if policy != "expert":
                raise UserError(f"--policy {policy!r}: the harness knows 'expert' (or give --checkpoint / --server)")
            self.who, self.name = ["--policy", "expert"], "expert"
            return
        if server is not None:
            self.who, self.name = ["--server", server], server
            return
        from atomvla_core.model.checkpoint import CheckpointError
        from atomvla_core.serve.server import checkpoint_server

        try:
            self.server = checkpoint_server(checkpoint, "127.0.0.1", 0, device)
        except (CheckpointError, FileNotFoundError, ValueError) as e:
            raise UserError(str(e)) from None
        meta = self.server.metadata
        if int(meta.get("action_dim", 0)) != 7 or int(meta.get("state_dim", 0)) != 8:
            raise UserError(
                f"--checkpoint {checkpoint}: its policy takes {meta.get('state_dim')}-D state and answers "
                f"{meta.get('action_dim')}-D actions ({meta.get('embodiment')}); LIBERO's Panda needs 8-D state "
                "and 7-D OSC_POSE actions: train a checkpoint on LIBERO data"
            )
        self.server.start()
        self.who, self.name = ["--server", f"ws://127.0.0.1:{self.server.port}"], str(checkpoint)

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()


def _options(tasks, trials, replan, image_size, max_steps, render_every_step, videos, prompt) -> list[str]:
    opts = ["--trials", str(trials), "--replan", str(replan), "--videos", str(videos), "--prompt", prompt]
    if tasks:
        opts += ["--tasks", tasks]
    if image_size:
        opts += ["--image-size", str(image_size)]
    if max_steps:
        opts += ["--max-steps", str(max_steps)]
    if render_every_step:
        opts.append("--render-every-step")
    return opts


def _report(out: Path, dirs: list[Path], policy: str) -> dict:
    from atomvla_core.libero.harness import load_records
    from atomvla_core.libero.summary import text_report, write_report

    episodes = load_records(d / "episodes.jsonl" for d in dirs if (d / "episodes.jsonl").exists())
    if not episodes:
        raise UserError("no episode finished")
    runs = [json.loads((d / "run.json").read_text()) for d in dirs if (d / "run.json").exists()]
    run = {"policy": policy, "protocol": runs[0].get("protocol", {}) if runs else {}, "runs": runs}
    if len(dirs) > 1:  # the report's links are relative to OUT, a suite's videos are in its own folder
        for e in episodes:
            if e.get("video"):
                e["video"] = f"{e['suite']}/{e['video']}"
    summary = write_report(out, episodes, run)
    typer.echo(text_report(summary))
    typer.echo(f"[eval libero] {len(episodes)} episodes; report: {out / 'index.html'}, {out / 'metrics.json'}")
    return summary


_SUITE_HELP = (
    "libero_spatial | libero_object | libero_goal | libero_10 | libero_90, or a PRO suite (e.g. libero_spatial_lan)."
)


@eval_app.command("libero")
def eval_libero_cmd(
    suite: str = typer.Option(..., help=_SUITE_HELP),
    out: Path = typer.Option(..., "--out", help="Report folder: episodes.jsonl, metrics.json, index.html, videos/."),
    checkpoint: Optional[Path] = typer.Option(
        None, help="An AtomVLA checkpoint for LIBERO's Panda (served here on loopback)."
    ),
    server: Optional[str] = typer.Option(
        None, help="ws://HOST:PORT of any policy served with openpi's protocol (ours or openpi's)."
    ),
    policy: str = typer.Option(
        "", help="expert: the scripted pick-and-place expert, from the sim's state (validates the harness)."
    ),
    tasks: Optional[str] = typer.Option(None, help="Comma-separated task indices, e.g. 0,3 (default: all)."),
    trials: int = typer.Option(50, min=1, max=50, help="Episodes per task: official initial states 0..N-1."),
    replan: int = typer.Option(4, min=1, help="Actions executed from each answered chunk (the paper's chunk: 4)."),
    image_size: Optional[int] = typer.Option(
        None, help="Square policy input (default: the server's metadata, else 224)."
    ),
    max_steps: Optional[int] = typer.Option(
        None, help="Policy steps per episode (default: the suite's: spatial 220, object 280, goal 300, 10 520, 90 400)."
    ),
    render_every_step: bool = typer.Option(
        False, help="Render on every step as the published clients do (the same observations, slower)."
    ),
    videos: int = typer.Option(2, min=0, help="Episodes recorded as MP4."),
    prompt: str = typer.Option(
        "auto",
        help="Instruction wording: task (task.language, openpi's), env (the BDDL's), auto (env for PRO _lan/_task, else task).",
    ),
    device: str = typer.Option("cpu", help="torch device of a --checkpoint."),
    workers: int = typer.Option(
        1, min=1, help="LIBERO harness processes side by side (one per core; a --checkpoint is served to all)."
    ),
) -> None:
    """LIBERO's protocol as openpi, OpenVLA-OFT and starVLA run it: per task, episode i from official
    init state i, env seed 7, 256x256 cameras, 10 settle steps, the suite's step budget, re-plan
    every --replan steps; success is the env's done flag. Rerun the same command to resume."""
    from atomvla_core.libero.protocol import ProtocolError, base_suite, prompt_source

    try:
        base_suite(suite)
        prompt_source(suite, prompt)
    except ProtocolError as e:
        raise UserError(str(e)) from None
    served = _Served(checkpoint, server, device, policy)
    try:
        _harness(
            suite,
            served.who,
            out,
            _options(tasks, trials, replan, image_size, max_steps, render_every_step, videos, prompt),
            workers,
        )
    finally:
        served.close()
    _report(out, [out], served.name)


@eval_app.command("libero-pro")
def eval_libero_pro_cmd(
    suites: str = typer.Option(
        "libero_spatial",
        "--suite",
        "--suites",
        help="Base suite(s), comma-separated: libero_goal, libero_spatial, libero_10, libero_object.",
    ),
    out: Path = typer.Option(
        ..., "--out", help="Report folder: one sub-folder per suite, metrics.json with the PRO table, index.html."
    ),
    checkpoint: Optional[Path] = typer.Option(
        None, help="An AtomVLA checkpoint for LIBERO's Panda (served here on loopback)."
    ),
    server: Optional[str] = typer.Option(None, help="ws://HOST:PORT of any policy served with openpi's protocol."),
    policy: str = typer.Option("", help="expert: the scripted pick-and-place expert."),
    tasks: Optional[str] = typer.Option(None, help="Comma-separated task indices (default: all)."),
    trials: int = typer.Option(50, min=1, max=50, help="Episodes per task."),
    replan: int = typer.Option(4, min=1, help="Actions executed from each answered chunk."),
    image_size: Optional[int] = typer.Option(
        None, help="Square policy input (default: the server's metadata, else 224)."
    ),
    videos: int = typer.Option(1, min=0, help="Episodes recorded as MP4 per suite."),
    original: bool = typer.Option(True, help="Also run each base suite itself (the table's 'original' column)."),
    device: str = typer.Option("cpu", help="torch device of a --checkpoint."),
    workers: int = typer.Option(1, min=1, help="LIBERO harness processes side by side (one per core)."),
) -> None:
    """The LIBERO-PRO table in the paper's layout: for each base suite, its _object (Obj), _swap (Pos),
    _lan (Sem) and _task (Task) variants, the same policy and protocol as `eval libero`."""
    from atomvla_core.libero.protocol import PRO_BASES, PRO_SUFFIXES

    bases = [s.strip() for s in suites.split(",") if s.strip()]
    unknown = [b for b in bases if b not in PRO_BASES]
    if unknown:
        raise UserError(f"--suite {unknown}: LIBERO-PRO perturbs {', '.join(PRO_BASES)}")
    names = [b + sfx for b in bases for sfx in ([""] if original else []) + list(PRO_SUFFIXES)]
    served = _Served(checkpoint, server, device, policy)
    opts = _options(tasks, trials, replan, image_size, None, False, videos, "auto")
    try:
        for name in names:
            _harness(name, served.who, out / name, opts, workers)
    finally:
        served.close()
    _report(out, [out / n for n in names], served.name)
