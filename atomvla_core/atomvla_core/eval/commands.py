"""The `atomvla eval bag|sim` command bodies: load the checkpoint, evaluate, write the report, print
a short summary. User mistakes raise EvalInputError (the CLI prints one line, no traceback)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from .errors import EvalInputError


def parse_delay(text: str) -> float | None:
    """'measured' -> None (use each inference's wall time), else seconds >= 0."""
    if text.strip().lower() == "measured":
        return None
    try:
        v = float(text)
    except ValueError:
        raise EvalInputError(f"--inference-delay {text!r}: use 'measured' or a number of seconds, e.g. 0.1") from None
    if v < 0:
        raise EvalInputError(f"--inference-delay {v}: must be >= 0")
    return v


def parse_camera_size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise EvalInputError(f"--camera-size {text!r}: use WIDTHxHEIGHT, e.g. 320x180") from None
    return (w, h)


def load_checkpoint(checkpoint: str | Path, device: str = "cpu", threads: int = 0):
    """AtomVLAPolicy from a checkpoint directory; CheckpointError -> EvalInputError."""
    import torch

    from atomvla_core.model.checkpoint import CheckpointError, load_policy

    if threads > 0:
        torch.set_num_threads(threads)
    try:
        return load_policy(checkpoint, device=device)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    except RuntimeError as e:  # e.g. a CUDA device that is not there
        raise EvalInputError(f"--checkpoint {checkpoint} on --device {device}: {e}") from None


def checkpoint_cameras(checkpoint: str | Path) -> tuple[str, ...]:
    """The cameras a checkpoint's policy sees, from its config.json only (no weights loaded)."""
    from atomvla_core.model.checkpoint import CheckpointError, read_checkpoint_config

    try:
        config, _ = read_checkpoint_config(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    except (OSError, ValueError) as e:
        raise EvalInputError(f"--checkpoint {checkpoint}: unreadable config.json ({e})") from None
    return tuple(config.backbone.cameras)


def _prepare_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise EvalInputError(f"--out {out} exists and is not a directory")
    if (out / "metrics.json").exists() and not overwrite:
        raise EvalInputError(
            f"--out {out} already holds a report (metrics.json); pass --overwrite or choose another folder"
        )
    out.mkdir(parents=True, exist_ok=True)


def eval_bag_command(
    files: Sequence[Path],
    checkpoint: Path,
    out: Path,
    *,
    device: str = "cpu",
    threads: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    **config,
) -> int:
    from rich.console import Console
    from rich.table import Table

    from .bag_eval import BagEvalConfig, evaluate_bags, preflight, resolve_bag_paths
    from .report import write_bag_report

    cfg = BagEvalConfig(**config)
    paths = resolve_bag_paths(files)
    bad = preflight(paths, checkpoint_cameras(checkpoint))  # fail before loading a large model
    if len(bad) == len(paths):
        raise EvalInputError("; ".join(r for _, r in bad))
    _prepare_out(Path(out), overwrite)
    policy = load_checkpoint(checkpoint, device, threads)
    result = evaluate_bags(paths, policy, cfg, progress=progress, checkpoint=str(checkpoint))
    index = write_bag_report(result, out)
    ov = result.overall()
    con = Console(stderr=False)
    t = Table(title=f"eval bag: {len(result.bags)} bag(s), {ov['chunks']} chunks")
    for c in ("bag", "frames", "arm MAE [rad]", "gripper agree", "switch jump [rad]", "notes"):
        t.add_column(c)
    for b in result.bags:
        m = b.errors.summary()
        g = b.gripper.summary()["overall"]
        j = b.smoothness.summary()["arm_jump_rad"]["mean"]
        t.add_row(
            b.path.name,
            str(b.frames),
            f"{m['arm_mae_rad']:.4f}",
            f"{100 * g:.1f} %" if g is not None else "-",
            f"{j:.4f}" if j is not None else "-",
            "damaged: " + b.damage.summary if b.damage else str(len(b.notes) or ""),
        )
    for f, why in result.failures:
        t.add_row(Path(f).name, "-", "-", "-", "-", f"[red]not evaluated: {why}[/red]")
    con.print(t)
    lat = ov["latency"]
    if lat["p50_ms"] is not None:
        con.print(f"latency p50 {lat['p50_ms']:.1f} ms, p90 {lat['p90_ms']:.1f} ms ({lat['count']} calls)")
    con.print(f"report: {index}")
    return 1 if result.failures else 0


SIM_POLICIES = ("checkpoint", "oracle", "privileged")


def default_checkpoint() -> Path:
    """The project's demo checkpoint (checkpoints/demo in the repository): what `eval sim` and
    `run sim` evaluate when no --checkpoint is given."""
    return Path(__file__).resolve().parents[3] / "checkpoints" / "demo"


def sim_policy(
    kind: str,
    checkpoint: Path | None,
    cfg,
    *,
    allow_train_seeds: bool = False,
    oracle_chunk_size: int = 10,
    device: str = "cpu",
    threads: int = 0,
) -> tuple[object, str, list[str]]:
    """(policy, label for the report, warnings) of `eval sim --policy KIND`; the training-seed check
    (eval/train_seeds.py) runs before any weights load."""
    from .train_seeds import check_eval_seeds

    if kind not in SIM_POLICIES:
        raise EvalInputError(f"--policy {kind!r}: use one of {' | '.join(SIM_POLICIES)}")
    if kind == "oracle":
        if checkpoint is not None:
            raise EvalInputError("--policy oracle replays the scripted expert and takes no --checkpoint; drop it")
        from .oracle import OraclePolicy

        return OraclePolicy(chunk_size=oracle_chunk_size, policy_rate_hz=cfg.policy_rate_hz), "oracle", []
    if checkpoint is None and kind == "checkpoint":
        checkpoint = default_checkpoint()
    if checkpoint is None:
        raise EvalInputError(f"--policy {kind} needs --checkpoint DIR")
    from atomvla_core.model.checkpoint import CheckpointError, read_training_data

    try:
        training = read_training_data(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    seeds = range(cfg.seed, cfg.seed + cfg.episodes)
    warnings = check_eval_seeds(training, seeds, allow_train_seeds=allow_train_seeds, checkpoint=str(checkpoint))
    if kind == "checkpoint":
        return load_checkpoint(checkpoint, device, threads), str(checkpoint), warnings
    import torch

    from .privileged import PrivilegedPolicy

    if threads > 0:
        torch.set_num_threads(threads)
    try:
        policy = PrivilegedPolicy.load(checkpoint)
    except CheckpointError as e:
        raise EvalInputError(f"--checkpoint: {e}") from None
    if abs(policy.rate_hz - cfg.policy_rate_hz) > 1e-9:
        warnings.append(
            f"{checkpoint} was trained on {policy.rate_hz:g} Hz chunks, the eval runs --policy-rate {cfg.policy_rate_hz:g}"
        )
    return policy, f"privileged:{checkpoint}", warnings


def eval_sim_command(
    checkpoint: Path | None,
    out: Path,
    *,
    task: str,
    episodes: int,
    perturbations: Sequence[str],
    policy: str = "checkpoint",
    allow_train_seeds: bool = False,
    oracle_chunk_size: int = 10,
    device: str = "cpu",
    threads: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    **config,
) -> int:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from rich.console import Console

    from .report import write_sim_report
    from .sim_eval import SimEvalConfig, evaluate_in_sim

    cfg = SimEvalConfig(task=task, episodes=episodes, perturbations=tuple(perturbations), **config)
    if cfg.num_samples is not None and policy != "checkpoint":
        raise EvalInputError(f"--samples applies to --policy checkpoint only, not {policy}")
    pol, label, warnings = sim_policy(
        policy,
        checkpoint,
        cfg,
        allow_train_seeds=allow_train_seeds,
        oracle_chunk_size=oracle_chunk_size,
        device=device,
        threads=threads,
    )
    con = Console()
    for w in warnings:
        con.print(f"[yellow]warning:[/yellow] {w}", soft_wrap=True, highlight=False)
    _prepare_out(Path(out), overwrite)
    result = evaluate_in_sim(pol, cfg, progress=progress, checkpoint=label)
    result.warnings.extend(warnings)
    index = write_sim_report(result, out)
    for r in result.per_perturbation():
        con.print(
            f"{r['perturbation']:>12}: {r['successes']}/{r['episodes']} = {100 * r['rate']:.1f} % "
            f"(95 % Wilson {100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f} %)"
        )
    con.print(f"report: {index}")
    return 0
