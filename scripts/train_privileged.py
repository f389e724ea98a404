"""Train the privileged baseline (atomvla_core/model/privileged.py, train/privileged.py): expert data straight from the
sim (no rendering), flow-matching training of the DiT head on ground-truth object tokens.

    .venv/bin/python scripts/train_privileged.py --episodes 150 --steps 3000 --out runs/priv_ckpt
    .venv/bin/atomvla eval sim --policy privileged --checkpoint runs/priv_ckpt --seed 1000 --episodes 20 ...

About 2-3 min of data and 2-4 min of training on one CPU thread. Seeds must stay below 1000
(the held-out evaluation layouts); the checkpoint records them, so `eval sim` refuses overlaps.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer

from atomvla_core.seeds import HELD_OUT_SEED


def main(
    out: Path = typer.Option(Path("runs/priv_ckpt"), help="Checkpoint directory to write."),
    episodes: int = typer.Option(150, min=1, help="Expert episodes (seeds SEED..SEED+N-1); failed ones are dropped."),
    seed: int = typer.Option(0, min=0, help="First layout seed (all must be < 1000: seeds >= 1000 are held out)."),
    task: str = typer.Option("cube_to_bowl", help="Sim task."),
    perturbation: str = typer.Option("none", help="Perturbation of the training layouts."),
    steps: int = typer.Option(3000, min=1, help="Optimizer steps."),
    batch_size: int = typer.Option(64, min=1, help="Samples per step (each with --repeats (tau, eps) draws)."),
    repeats: int = typer.Option(2, min=1, help="Repeated diffusion steps per sample."),
    lr: float = typer.Option(1e-3, help="Peak AdamW learning rate (warm-up, then cosine)."),
    train_seed: int = typer.Option(0, help="Seed of init, batches and noise."),
    threads: int = typer.Option(1, min=1, help="torch CPU threads (1 is fastest for this tiny model)."),
    overwrite: bool = typer.Option(False, help="Replace an existing privileged checkpoint at --out."),
    progress: bool = typer.Option(True, help="Progress bars."),
) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from atomvla_core.train.privileged import PrivilegedTrainConfig, generate_expert_data, train_privileged

    last = seed + episodes - 1
    if last >= HELD_OUT_SEED:
        raise SystemExit(
            f"error: seeds {seed}..{last} reach the held-out range (>= {HELD_OUT_SEED}); "
            f"use --seed/--episodes so that the last seed is below {HELD_OUT_SEED}"
        )
    torch.set_num_threads(threads)
    try:
        cfg = PrivilegedTrainConfig(steps=steps, batch_size=batch_size, repeats=repeats, lr=lr, seed=train_seed)
        data = generate_expert_data(range(seed, last + 1), task=task, perturbation=perturbation, progress=progress)
        res = train_privileged(data, out, cfg, progress=progress, overwrite=overwrite)
    except (ValueError, FileExistsError, RuntimeError, KeyError) as e:
        raise SystemExit(f"error: {str(e).strip(chr(39))}") from None
    failed = f", {len(data.failed_seeds)} expert failures dropped ({data.failed_seeds})" if data.failed_seeds else ""
    print(
        f"privileged -> {res.checkpoint}: {len(data.seeds)} episodes ({len(data)} frames){failed}; "
        f"loss {res.losses[0]:.4f} -> {res.losses[-1]:.4f} in {steps} steps, {res.wall_s:.0f} s"
    )


if __name__ == "__main__":
    sys.exit(typer.run(main))
