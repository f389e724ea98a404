"""`atomvla train sft`: options -> policy config -> episodes -> train_sft, and a one-line summary."""

from __future__ import annotations

from collections import Counter

from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from .root import GROUPS, UserError

if TYPE_CHECKING:
    from atomvla_core.train.sft import SFTResult

train_app = GROUPS["train"]


@train_app.command("sft")
def train_sft_cmd(
    config: str = typer.Option(
        "tiny",
        help="Policy config: tiny (toy widths, 3 views at 64x64) | demo (the demo checkpoint's: head view 96x160) | qwen3vl-4b.",
    ),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset directory (atomvla dataset export)."),
    synthetic: bool = typer.Option(False, help="Train on generated episodes (a pick-and-place toy task)."),
    steps: int = typer.Option(..., min=1, help="Total optimizer steps (with --resume: continue up to this)."),
    out: Path = typer.Option(..., help="Checkpoint directory to write (and to resume from)."),
    batch_size: int = typer.Option(8, min=1, help="Samples per process (per GPU) and step."),
    lr: float = typer.Option(5e-4, help="AdamW learning rate."),
    schedule: str = typer.Option("constant", help="lr after warm-up: constant | cosine."),
    warmup: int = typer.Option(0, min=0, help="Linear warm-up steps."),
    repeats: int = typer.Option(4, min=1, help="Repeated diffusion steps: (tau, eps) draws per sample."),
    grad_clip: float = typer.Option(1.0, min=0.0, help="Max gradient norm (0: off)."),
    weights: Optional[Path] = typer.Option(
        None, help="Local Qwen3-VL weights directory (safetensors + tokenizer); none: random init."
    ),
    train_backbone: Optional[bool] = typer.Option(
        None, "--train-backbone/--freeze-backbone", help="Default: the config's (trainable)."
    ),
    input_mode: Optional[str] = typer.Option(None, help="image_only | instruction | instruction_subtask (default)."),
    chunk_size: Optional[int] = typer.Option(None, min=1, help="Action horizon N (default: the config's, 10)."),
    context_positions: Optional[int] = typer.Option(
        None,
        min=0,
        help="Learned position embeddings on the first N context tokens of the head (default: the config's; 0: none).",
    ),
    mixed_precision: str = typer.Option("auto", help="auto (bf16 on CUDA, off on CPU) | bf16 | off."),
    strategy: str = typer.Option(
        "ddp",
        help="Under torchrun: ddp (replicate the model) | fsdp (FSDP2: shard parameters, gradients and optimizer "
        "state per backbone layer and DiT block; bf16 parameters with fp32 gradient reduction when mixed precision "
        "is on; not resumable yet).",
    ),
    device: str = typer.Option("auto", help="auto | cpu | cuda (under torchrun each rank takes its LOCAL_RANK GPU)."),
    save_every: int = typer.Option(0, min=0, help="Checkpoint every N steps (0: at the end only)."),
    log_every: int = typer.Option(1, min=1, help="Metrics (metrics.jsonl) every N steps."),
    seed: int = typer.Option(0, help="Seed of init, data order and noise."),
    workers: int = typer.Option(0, min=0, help="DataLoader worker processes."),
    stream: bool = typer.Option(
        False,
        help="Keep only states/actions in memory and decode each sample's frames from the dataset's mp4s in the "
        "DataLoader workers (for datasets larger than RAM; use with --workers N; benchmarks/dataloader.py).",
    ),
    prefetch: int = typer.Option(2, min=1, help="Batches each DataLoader worker prepares ahead."),
    gradient_checkpointing: bool = typer.Option(
        False, help="Recompute backbone activations in backward (less memory)."
    ),
    state_noise: float = typer.Option(
        0.0,
        min=0.0,
        help="Std of noise on the normalised proprioceptive state in training (against copying one's own motion).",
    ),
    state_dropout: float = typer.Option(
        0.0,
        min=0.0,
        max=0.99,
        help="Probability that a training sample's state is zeroed (the head must read the pose from the images).",
    ),
    action_mode: Optional[str] = typer.Option(
        None,
        help="What the head predicts: absolute (joint targets) | delta (arm targets relative to the chunk's state; "
        "the runtime adds the measured state back). Default: the config's (absolute).",
    ),
    object_loss: float = typer.Option(
        0.0,
        min=0.0,
        help="Weight of the auxiliary object-position loss: a training-only readout of where the bowl and the cube "
        "are on the table, from the head's context (sim demos only: targets from their layouts; 0: off).",
    ),
    object_conditioning: bool = typer.Option(
        False,
        help="Feed the object probe's readout (where it sees the bowl and the cube) into the head's conditioning, "
        "at training and at inference (needs --object-loss > 0; with --init the new input starts at zero).",
    ),
    init: Optional[Path] = typer.Option(
        None, help="Warm start from this checkpoint's weights (a new run; new zero-initialised parameters allowed)."
    ),
    stop_after: int = typer.Option(
        0, min=0, help="Stop and save after this many steps; the lr schedule stays that of --steps (0: run to --steps)."
    ),
    episodes: int = typer.Option(8, min=1, help="With --synthetic: how many episodes."),
    episode_length: int = typer.Option(20, min=8, help="With --synthetic: frames per episode."),
    resume: bool = typer.Option(False, help="Continue the run saved in --out (weights, optimizer, step, RNG)."),
    overwrite: bool = typer.Option(False, help="Start over even if --out already holds a checkpoint."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
) -> None:
    """Supervised flow-matching training of the policy. DDP: torchrun --nproc_per_node G -m atomvla_core.cli train sft ..."""
    import os

    from atomvla_core.model.checkpoint import CheckpointError

    try:
        _, summary = run_sft(
            config,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            synthetic_length=episode_length,
            weights=weights,
            train_backbone=train_backbone,
            input_mode=input_mode,
            chunk_size=chunk_size,
            context_positions=context_positions,
            object_probe=object_loss > 0,
            object_conditioning=object_conditioning,
            action_mode=action_mode,
            resume=resume,
            overwrite=overwrite,
            batch_size=batch_size,
            lr=lr,
            lr_schedule=schedule,
            warmup_steps=warmup,
            diffusion_repeats=repeats,
            grad_clip=grad_clip,
            mixed_precision=mixed_precision,
            strategy=strategy,
            device=device,
            save_every=save_every,
            log_every=log_every,
            seed=seed,
            num_workers=workers,
            prefetch=prefetch,
            stream=stream,
            gradient_checkpointing=gradient_checkpointing,
            progress=progress,
            state_noise=state_noise,
            state_dropout=state_dropout,
            object_loss_weight=object_loss,
            init_from=str(init) if init else None,
            stop_after=stop_after,
        )
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError, CheckpointError) as e:
        raise UserError(str(e)) from None
    if int(os.environ.get("RANK", "0")) == 0:
        typer.echo(summary)


def training_data(episodes, dataset: Path | None) -> dict:
    """config.json's "training_data": task, layout seeds, perturbations (eval sim checks overlap)."""
    from atomvla_core.data.provenance import summarize_training_data

    # the subtask plans the policy learns: the runtime planner maps a user's wording onto one of
    # them and hands the policy no other subtask text (subtasks/known_plans.py)
    plans = sorted({tuple(s.instruction for s in e.subtasks) for e in episodes if e.subtasks})
    # per plan, the instruction its demos were most often given: the policy is handed that wording
    # for any instruction that names the plan (subtasks/known_plans.InstructionMap)
    wordings: dict[tuple[str, ...], Counter[str]] = {p: Counter() for p in plans}
    for e in episodes:
        if e.subtasks:
            wordings[tuple(s.instruction for s in e.subtasks)][e.instruction] += 1
    record = {"plans": [list(p) for p in plans], "plan_instructions": [wordings[p].most_common(1)[0][0] for p in plans]}
    if dataset is None:  # generated toy episodes: no sim layouts to overlap with
        return {"episodes": len(episodes), "sources": ["synthetic"], **record}
    return {
        **summarize_training_data(e.meta.get("provenance") for e in episodes),
        "dataset": str(Path(dataset).resolve()),
        **record,
    }


def run_sft(
    config: str,
    out: Path,
    steps: int,
    *,
    dataset: Path | None = None,
    synthetic: bool = False,
    synthetic_episodes: int = 8,
    synthetic_length: int = 20,
    weights: Path | None = None,
    train_backbone: bool | None = None,
    input_mode: str | None = None,
    chunk_size: int | None = None,
    context_positions: int | None = None,
    object_probe: bool = False,
    object_conditioning: bool = False,
    action_mode: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    **sft_options,
) -> tuple[SFTResult, str]:
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.train.sft import SFTConfig, train_sft

    if (dataset is None) == (not synthetic):
        raise ValueError("give exactly one of --dataset DATASET or --synthetic")
    policy_config = get_policy_config(config)
    changes: dict = {}
    if weights is not None:
        if not Path(weights).is_dir():
            raise FileNotFoundError(f"--weights {weights}: not a directory (a local Qwen3-VL download)")
        changes["backbone.weights_dir"] = str(Path(weights).resolve())
    if train_backbone is not None:
        changes["backbone.trainable"] = train_backbone
    if input_mode is not None:
        changes["backbone.input_mode"] = input_mode
    if chunk_size is not None:
        changes["head.chunk_size"] = chunk_size
    if context_positions is not None:
        changes["head.context_positions"] = context_positions
    if action_mode is not None:
        changes["action_mode"] = action_mode
    if object_probe and not resume:  # a resumed run keeps its saved probe
        changes["object_probe"] = True
    if object_conditioning and not resume:  # likewise its head
        if not object_probe:
            raise ValueError("--object-conditioning feeds the object probe to the head: give --object-loss W > 0 too")
        from atomvla_core.model.object_probe import OBJECT_DIMS

        changes["head.object_inputs"] = OBJECT_DIMS
    if changes:
        policy_config = policy_config.replace(**changes)
    if resume and changes:
        raise ValueError(
            "--resume continues the saved run with its saved config; drop the model options "
            f"({', '.join(k.split('.')[-1] for k in changes)})"
        )
    cfg = SFTConfig(steps=steps, **{k: v for k, v in sft_options.items() if v is not None})
    cams, hw = policy_config.backbone.cameras, policy_config.backbone.image_size
    if resume:  # the saved config decides cameras and resolution
        from atomvla_core.model.checkpoint import read_checkpoint_config

        saved, _ = read_checkpoint_config(out)
        cams, hw = saved.backbone.cameras, saved.backbone.image_size
    if synthetic:
        from atomvla_core.train.synthetic import synthetic_episodes as make

        episodes = make(synthetic_episodes, length=synthetic_length, image_hw=hw, seed=cfg.seed, cameras=cams)
    else:
        from atomvla_core.train.datasets import load_dataset_episodes

        episodes = load_dataset_episodes(dataset, cams, image_size=hw, progress=cfg.progress, stream=cfg.stream)
    record = training_data(episodes, dataset)
    if cfg.init_from:  # the warm start's training data (and its ancestors') carries over
        from atomvla_core.data.provenance import with_lineage
        from atomvla_core.model.checkpoint import read_training_data

        record = with_lineage(record, read_training_data(cfg.init_from), cfg.init_from, "sft --init")
    result = train_sft(policy_config, episodes, out, cfg, resume=resume, overwrite=overwrite, provenance=record)
    if not result.losses:
        return result, f"sft: {out} is already at step {result.end_step}; nothing trained"
    frames = sum(len(e) for e in episodes)
    return result, (
        f"sft -> {result.checkpoint}: steps {result.start_step}..{result.end_step} on {len(episodes)} "
        f"episodes ({frames} frames), loss {result.losses[0]:.4f} -> {result.losses[-1]:.4f}"
    )
