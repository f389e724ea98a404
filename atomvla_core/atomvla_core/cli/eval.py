"""`atomvla eval sim`: closed-loop success in MuJoCo (atomvla_core.eval). `eval bag` is in
cli/eval_bag.py; `eval ros` (over the ROS graph) comes from atomvla_ros."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import typer

from atomvla_core.seeds import DEV_SEEDS, TEST_SEEDS

from .root import GROUPS, UserError

eval_app = GROUPS["eval"]


@eval_app.command("sim")
def eval_sim_cmd(
    checkpoint: Optional[Path] = typer.Option(
        None,
        "--checkpoint",
        help="Policy checkpoint directory (--policy checkpoint or privileged; default for checkpoint: the project's demo checkpoint, checkpoints/demo).",
    ),
    policy: str = typer.Option(
        "checkpoint",
        help="checkpoint (the VLA at --checkpoint) | oracle (the scripted expert's own plan: the control path's ceiling) | privileged (ground-truth object poses, scripts/train_privileged.py) | server (a policy served in openpi's protocol at --server).",
    ),
    server: Optional[str] = typer.Option(
        None,
        help="ws://HOST:PORT of a policy server in openpi's protocol (`atomvla serve`, or a peer's) for --policy "
        "server (implied by --server); its metadata's training_data is checked against the seeds.",
    ),
    allow_train_seeds: bool = typer.Option(
        False,
        help="Evaluate even on layout seeds the checkpoint (or an ancestor) records as training data, "
        "or a checkpoint that records no training data.",
    ),
    oracle_chunk_size: int = typer.Option(10, min=1, help="--policy oracle: steps per chunk."),
    task: str = typer.Option("cube_to_bowl", help="Sim task (atomvla_core.sim.TASKS)."),
    episodes: int = typer.Option(
        10, help="Episodes per perturbation (seeds SEED..SEED+N-1, the same under every perturbation)."
    ),
    perturbation: list[str] = typer.Option(
        ["none"],
        "--perturbation",
        help="none | position | distractor | height | paraphrase | all; repeat or comma-separate for several.",
    ),
    out: Path = typer.Option(..., "--out", help="Report folder: metrics.json, index.html, plots/*.png."),
    max_duration: float | None = typer.Option(
        None,
        help="Longest episode in sim seconds (ends earlier on success). Default: the task's own, 30 s "
        "(drawer_tidy 50 s: its expert takes 28-31 s).",
    ),
    seed: int = typer.Option(
        DEV_SEEDS.start,
        help=f"Seed of the first episode (default: the development range {DEV_SEEDS.start}-{DEV_SEEDS.stop - 1}; "
        f"the test range {TEST_SEEDS.start}-{TEST_SEEDS.stop - 1} is for each final checkpoint once).",
    ),
    policy_rate: float = typer.Option(15.0, help="Policy rate (Hz): chunk step i is t_obs + i / rate."),
    inference_delay: str = typer.Option(
        "0.05",
        help="Sim time that passes per inference: a fixed delay in seconds (default 0.05, about the demo "
        "checkpoint's median on 2 CPU cores, so a result does not depend on the machine's load), or "
        "'measured' (each inference's wall time: what this machine would give a real robot).",
    ),
    camera_size: Optional[str] = typer.Option(
        "320x180",
        help="WIDTHxHEIGHT rendered for every camera (default 320x180: what `sim collect` records the demos at and the ROS shim renders).",
    ),
    num_steps: Optional[int] = typer.Option(None, help="Flow-matching Euler steps (default: the checkpoint's)."),
    samples: Optional[int] = typer.Option(
        None,
        "--samples",
        help="Chunks drawn per inference and averaged (default: the checkpoint's flow.num_samples).",
    ),
    plan_file: Optional[Path] = typer.Option(
        None,
        help="Subtask plan file for the monitor (default: the instruction templates, then the trained plan the "
        "instruction names).",
    ),
    instruction: Optional[str] = typer.Option(
        None, help="Give every episode this instruction (your own words) instead of its layout's."
    ),
    known_plans: bool = typer.Option(
        True,
        "--known-plans/--templates-only",
        help="Map each instruction onto a plan the policy was trained on (default), or read plans off the "
        "wording with the templates alone (the monitor before issue 26: for comparisons).",
    ),
    trained_wording: bool = typer.Option(
        True,
        "--trained-wording/--raw-wording",
        help="Give the policy the training wording of the plan an instruction names (default, as policy_node "
        "does), or the instruction as worded (the policy before: for comparisons).",
    ),
    device: str = typer.Option("cpu", help="torch device (cpu, cuda, cuda:N)."),
    threads: int = typer.Option(0, help="CPU threads for torch (0: torch's default; with --workers: 1 each)."),
    envs: int = typer.Option(
        1,
        min=1,
        help="Episodes stepped together per process, with one batched policy call per cycle (needs a fixed --inference-delay).",
    ),
    workers: int = typer.Option(
        1, min=1, help="Processes sharing the episodes (one per CPU core is fastest; needs a fixed --inference-delay)."
    ),
    overwrite: bool = typer.Option(
        False, help="Replace a report already in --out (without it an interrupted run resumes there)."
    ),
) -> None:
    """Closed loop in MuJoCo through the robot's control path (scheduler, ChunkStreamer, safety
    envelope, subtask monitor): success rate with a Wilson 95 % interval per perturbation."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the mujoco import
    from .parsing import parse_delay, parse_size

    if server and policy == "checkpoint":
        policy = "server"
    try:
        code = _eval_sim(
            checkpoint,
            out,
            task=task,
            episodes=episodes,
            perturbations=[p.strip() for e in perturbation for p in e.split(",") if p.strip()],
            policy=policy,
            server=server,
            allow_train_seeds=allow_train_seeds,
            oracle_chunk_size=oracle_chunk_size,
            device=device,
            threads=threads,
            overwrite=overwrite,
            max_duration_s=max_duration,
            seed=seed,
            policy_rate_hz=policy_rate,
            inference_delay_s=parse_delay(inference_delay),
            camera_size=parse_size(camera_size, "--camera-size"),
            num_steps=num_steps,
            num_samples=samples,
            plan_file=str(plan_file) if plan_file else None,
            instruction=instruction,
            use_known_plans=known_plans,
            trained_wording=trained_wording,
            envs=envs,
            workers=workers,
        )
    except ValueError as e:  # EvalInputError, bad option values
        raise UserError(str(e)) from None
    raise typer.Exit(code)


# ---- command bodies: evaluate, write the report, print a summary ----
def _eval_sim(
    checkpoint: Path | None,
    out: Path,
    *,
    task: str,
    episodes: int,
    perturbations: Sequence[str],
    policy: str = "checkpoint",
    server: str | None = None,
    allow_train_seeds: bool = False,
    oracle_chunk_size: int = 10,
    device: str = "cpu",
    threads: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    use_known_plans: bool = True,
    **config,
) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console

    import shutil

    from atomvla_core.eval.episode_store import EpisodeStore
    from atomvla_core.eval.errors import EvalInputError
    from atomvla_core.eval.policies import checkpoint_cameras, sim_policy_factory
    from atomvla_core.eval.report import prepare_report_dir, write_sim_report
    from atomvla_core.eval.sim_eval import SimEvalConfig, evaluate_in_sim

    from atomvla_core.eval.policies import known_plans

    from atomvla_core.paths import demo_checkpoint

    served = None
    if policy == "server" and server:  # what the served policy trained on (its plans), from its metadata
        from atomvla_core.eval.policies import server_metadata

        served = server_metadata(server).get("training_data")
    plans, plans_note = known_plans(
        None if policy == "oracle" else (checkpoint or (demo_checkpoint() if policy == "checkpoint" else None)),
        task,
        training_data=served,
    )
    if not use_known_plans:
        plans, plans_note = (), None
    cfg = SimEvalConfig(
        task=task, episodes=episodes, perturbations=tuple(perturbations), known_plans=plans or None, **config
    )
    if cfg.num_samples is not None and policy != "checkpoint":
        raise EvalInputError(f"--samples applies to --policy checkpoint only, not {policy}")
    if cfg.workers > 1 and policy == "checkpoint" and checkpoint is not None:
        checkpoint_cameras(checkpoint)  # a broken checkpoint fails here, not in the workers
    pol, label, warnings, factory = sim_policy_factory(
        policy,
        checkpoint,
        cfg,
        allow_train_seeds=allow_train_seeds,
        oracle_chunk_size=oracle_chunk_size,
        device=device,
        threads=threads if cfg.workers == 1 else 1,
        build=cfg.workers == 1,
        server=server,
    )
    con = Console()
    if plans_note:
        warnings.append(plans_note)
    for w in warnings:
        con.print(f"[yellow]warning:[/yellow] {w}", soft_wrap=True, highlight=False)
    prepare_report_dir(out, overwrite, resumable=True)
    episodes_dir = Path(out) / "episodes"
    if overwrite and episodes_dir.exists():
        shutil.rmtree(episodes_dir)
    store = EpisodeStore(episodes_dir, cfg, label)
    already = len(store.load_all())
    if already:
        con.print(f"resuming {out}: {already} episode(s) already evaluated there", highlight=False)
    result = evaluate_in_sim(pol, cfg, progress=progress, checkpoint=label, store=store, policy_factory=factory)
    result.warnings.extend(warnings)
    index = write_sim_report(result, out)
    for r in result.per_perturbation():
        con.print(
            f"{r['perturbation']:>12}: {r['successes']}/{r['episodes']} = {100 * r['rate']:.1f} % "
            f"(95 % Wilson {100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f} %)"
        )
    con.print(f"report: {index}")
    return 0


@eval_app.command("compare")
def eval_compare_cmd(
    a: Path = typer.Argument(..., help="Report folder of the first evaluation (its metrics.json)."),
    b: Path = typer.Argument(..., help="Report folder of the second, on the same seeds and perturbations."),
    label_a: str = typer.Option("A", help="Name of the first in the table."),
    label_b: str = typer.Option("B", help="Name of the second in the table."),
    pool: str = typer.Option(
        "distractor,height,paraphrase,position",
        help="Perturbations pooled into one more row (default: the generalisation set, in equal shares when "
        "each was run on the same seeds).",
    ),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the rows here as JSON."),
) -> None:
    """Paired comparison of two closed-loop evaluations episode by episode: per perturbation each
    run's successes with a Wilson 95 % interval, the discordant pairs and the exact McNemar p-value
    (episodes held by only one run are left out, and counted)."""
    import json

    from atomvla_core.eval.compare import compare_outcomes, format_rows, load_outcomes
    from atomvla_core.eval.errors import EvalInputError

    try:
        rows, unpaired = compare_outcomes(
            load_outcomes(a), load_outcomes(b), pooled=tuple(p.strip() for p in pool.split(",") if p.strip())
        )
    except EvalInputError as e:
        raise UserError(str(e)) from None
    typer.echo(format_rows(rows, label_a, label_b))
    if unpaired:
        typer.echo(f"({unpaired} episode(s) held by one run only: left out)")
    if json_out:
        json_out.write_text(json.dumps([r.to_dict() for r in rows], indent=1))
