"""`atomvla study run | reward-check | serve-eval`: the issue-27 study (configs/study.yaml) as one resumable
pipeline, the check of the reward against the sim, and a peer's checkpoint evaluated behind its own server."""

from __future__ import annotations

from pathlib import Path

import typer

from .root import GROUPS, UserError

study_app = GROUPS["study"]


@study_app.command("run")
def study_run(
    config: Path = typer.Option(
        Path("configs/study.yaml"), help="Study config: tasks, demos, training budget, rows, evaluation."
    ),
    out: Path = typer.Option(
        ..., "--out", help="Folder for everything the study makes (demos, dataset, rows, evals, report)."
    ),
    rows: str | None = typer.Option(
        None, help="Comma-separated rows to train and evaluate (default: all in the config)."
    ),
    tasks: str | None = typer.Option(
        None, help="Comma-separated tasks to evaluate (default: all); the rows train on every task's demos."
    ),
    dry_run: bool = typer.Option(False, help="List what would run (and what is done), run nothing."),
    jobs: int = typer.Option(2, min=1, help="Demo collections run at once (one core each)."),
    only: str | None = typer.Option(
        None,
        help="Comma-separated kinds of step to run now: collect, export, train, world_model, grpo, eval, report (e.g. "
        "collect,export "
        "here and train on a GPU host later); default: all.",
    ),
    seed_range: str = typer.Option(
        "test",
        "--range",
        help="Evaluation seeds: development (eval.dev_seed, compare variants here) or test (eval.seed: each "
        "final row once, the numbers that go in tables).",
    ),
) -> None:
    """Collect, export, train each row (same demos, same steps), evaluate every row on the same
    held-out seeds, and write OUT/cells.json + OUT/report.md. A rerun skips what finished and
    resumes what did not; a finished step the config now changes is refused."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from atomvla_core.study.pipeline import StudyError, load_study_config, run_study

    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    try:
        cfg = load_study_config(config)
        run_study(
            cfg,
            out,
            rows=split(rows),
            tasks=split(tasks),
            dry_run=dry_run,
            echo=typer.echo,
            jobs=jobs,
            seed_range=seed_range,
            only=split(only),
        )
    except StudyError as e:
        raise UserError(str(e)) from None


@study_app.command("serve-eval", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def study_serve_eval(
    ctx: typer.Context,
    python: Path = typer.Option(
        Path(".venv/lerobot/bin/python"), help="The peer's interpreter (LeRobot's venv: make lerobot-venv)."
    ),
    checkpoint: Path = typer.Option(..., help="The peer's checkpoint (lerobot-train's pretrained_model/ folder)."),
) -> None:
    """Serve a peer's checkpoint (a LeRobot policy: atomvla_core/peers/lerobot_server.py) on 127.0.0.1 from
    its own venv and run `atomvla eval sim ARGS --policy server` against it; the server stops afterwards.
    ARGS (after --) are eval sim's own: --task, --seed, --episodes, --out, ..."""
    from atomvla_core.study.peer import PeerError, peer_python, serve_and_eval

    try:
        rc = serve_and_eval(peer_python({"python": str(python)}), checkpoint, list(ctx.args))
    except PeerError as e:
        raise UserError(str(e)) from None
    raise typer.Exit(rc)


@study_app.command("reward-check")
def study_reward_check(
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    episodes: int = typer.Option(10, min=1, help="Held-out seeds SEED..SEED+N-1 (development range by default)."),
    seed: int = typer.Option(1000, min=1000, help="First seed (>= 1000: never a training seed)."),
    world_model: Path | None = typer.Option(
        None, help="World-model checkpoint (`atomvla train world-model`): adds its -E_sub, -E_goal and reward."
    ),
    k: int = typer.Option(8, min=2, help="Candidate chunks per state (the expert's own and K-1 perturbed)."),
    out: Path = typer.Option(..., "--out", help="JSON report: every state's candidates, outcomes and scores."),
) -> None:
    """Does the reward rank a state's candidate chunks like the sim? Executes K candidates from the
    same saved MuJoCo state at states along the expert's demonstrations and prints each scorer's
    mean Spearman correlation with the real progress and the eventual success (study/reward_check.py)."""
    import json
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from atomvla_core.study.reward_check import RewardCheckConfig, reward_check

    try:
        rep = reward_check(
            task, range(seed, seed + episodes), str(world_model) if world_model else None, RewardCheckConfig(k=k)
        )
    except (ValueError, FileNotFoundError) as e:
        raise UserError(str(e)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rep, indent=1) + "\n")
    for outcome, rows in rep["summary"].items():
        for name, s in rows.items():
            ci = "" if s["ci95"] is None else f" [{s['ci95'][0]:+.2f}, {s['ci95'][1]:+.2f}]"
            mean = "n/a" if s["mean"] is None else f"{s['mean']:+.3f}"
            typer.echo(f"{outcome:<9} {name:<10} Spearman {mean}{ci} over {s['states']} states")
    typer.echo(f"wrote {out}")
