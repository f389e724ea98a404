"""`atomvla study run`: the issue-27 study (configs/study.yaml) as one resumable pipeline."""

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
        help="Comma-separated kinds of step to run now: collect, export, train, eval, report (e.g. collect,export "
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
