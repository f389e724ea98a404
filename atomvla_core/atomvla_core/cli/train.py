"""`atomvla train plan|world-model|grpo`: memory plans and Stage II (atomvla_core.train, world_model).
`atomvla train sft` is in cli/train_sft.py."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .root import GROUPS, UserError

train_app = GROUPS["train"]


@train_app.command("plan")
def train_plan_cmd(
    config: str = typer.Option("qwen3vl-4b", help="Registered policy config: tiny | demo | qwen3vl-4b."),
    batch: int = typer.Option(8, min=1, help="Micro-batch per GPU."),
    gpus: str = typer.Option("1,8,16", help="Comma-separated GPU counts to plan for."),
    gpu_gb: float = typer.Option(80.0, help="GPU memory in GB for the 'fits' column (90 % usable)."),
    no_checkpointing: bool = typer.Option(
        False, "--with-no-checkpointing", help="Also list the rows without activation checkpointing."
    ),
) -> None:
    """Memory per GPU of SFT, DDP vs FSDP2, computed from the meta-device model (parameters, gradients,
    AdamW, FSDP units in flight, activations measured from one layer of each stack): a Markdown table.
    The rules and what is not counted: atomvla_core/train/memory_plan.py."""
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.train.memory_plan import markdown, plan

    try:
        counts = [int(g) for g in gpus.split(",") if g.strip()]
        if not counts or min(counts) < 1:
            raise ValueError
    except ValueError:
        raise UserError(f"--gpus {gpus!r}: expected positive integers like 1,8,16") from None
    try:
        cfg = get_policy_config(config)
    except (KeyError, ValueError) as e:
        raise UserError(str(e)) from None
    rows, facts = plan(cfg, batch, counts, (False, True) if no_checkpointing else (True,))
    typer.echo(markdown(config, rows, facts, gpu_gb), nl=False)


@train_app.command("world-model")
def train_world_model_cmd(
    config: str = typer.Option("tiny", help="World-model config: tiny | vitl-256."),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset directory."),
    synthetic: bool = typer.Option(False, help="Train on generated episodes whose images depend on the state."),
    steps: int = typer.Option(1000, help="Optimiser steps."),
    out: Path = typer.Option(
        ..., help="Checkpoint directory to write (config.json, model.safetensors, metrics.jsonl)."
    ),
    episodes: int = typer.Option(48, help="With --synthetic: how many episodes to generate."),
    horizon: Optional[int] = typer.Option(None, help="Chunk length N (must equal the policy's chunk size)."),
    num_blocks: Optional[int] = typer.Option(None, help="Time blocks the chunk is split into (divides N)."),
    cameras: Optional[str] = typer.Option(None, help="Cameras the encoder sees, comma-separated (default: head)."),
    encoder_dir: Optional[str] = typer.Option(
        None, help="Local V-JEPA2 directory (safetensors); default: the config's."
    ),
    batch_size: Optional[int] = typer.Option(None, help="Samples per step."),
    lr: Optional[float] = typer.Option(None, help="Peak AdamW learning rate."),
    cache_dir: Optional[str] = typer.Option(None, help="Directory for cached V-JEPA2 encodings (safetensors)."),
    device: Optional[str] = typer.Option(None, help="torch device (cpu, cuda)."),
    seed: Optional[int] = typer.Option(None, help="Random seed."),
    save_every: Optional[int] = typer.Option(
        None, min=0, help="Checkpoint (with a resumable train state) every N steps (default 0: at the end only)."
    ),
    resume: bool = typer.Option(
        False,
        help="Continue the run saved in --out up to --steps (same data and options; an interrupted-and-resumed "
        "run equals an uninterrupted one).",
    ),
) -> None:
    """Train the action-conditioned latent world model (frozen V-JEPA2 + V-JEPA 2-AC predictor)."""
    from atomvla_core.train.world_model import run_world_model_training

    try:
        final = run_world_model_training(
            config,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            horizon=horizon,
            num_blocks=num_blocks,
            cameras=tuple(cameras.split(",")) if cameras else None,
            encoder_dir=encoder_dir,
            batch_size=batch_size,
            lr=lr,
            cache_dir=cache_dir,
            device=device,
            seed=seed,
            save_every=save_every,
            resume=resume,
        )
    except (ValueError, FileNotFoundError, KeyError) as e:
        raise UserError(str(e)) from None
    typer.echo(
        f"world model -> {out}: val L1 {final['val_l1_final']:.4f} (copy baseline {final['val_l1_copy_baseline']:.4f}), "
        f"ranking accuracy {final['ranking_acc']:.3f} (latent terms only {final['ranking_acc_latent']:.3f}, chance 0.5)"
    )


@train_app.command("grpo")
def train_grpo_cmd(
    init: Path = typer.Option(..., help="SFT policy checkpoint to start from (and pi_ref)."),
    world_model: Optional[Path] = typer.Option(
        None, help="World-model checkpoint (atomvla train world-model); needed with --reward world-model."
    ),
    reward: str = typer.Option(
        "world-model",
        help="What scores the candidate chunks: world-model (the subgoal reward of method.md) or sim (each "
        "candidate executed in MuJoCo from the replayed demo's state: sim demos only, train/sim_reward.py).",
    ),
    dataset: Optional[Path] = typer.Option(None, help="LeRobot v3 dataset whose frames are the GRPO states."),
    synthetic: bool = typer.Option(False, help="Use generated episodes (the world model's synthetic task)."),
    steps: int = typer.Option(100, help="GRPO updates."),
    out: Path = typer.Option(..., help="Policy checkpoint directory to write."),
    episodes: int = typer.Option(8, help="With --synthetic: how many episodes to generate."),
    states_per_step: Optional[int] = typer.Option(None, help="States per update and process (default 4)."),
    candidates: Optional[int] = typer.Option(None, help="K candidate chunks per state (default 10)."),
    noise_level: Optional[float] = typer.Option(None, help="Flow-SDE noise level a (default 0.7)."),
    kl_weight: Optional[float] = typer.Option(None, help="lambda of the KL to the SFT head (default 0.01)."),
    lr: Optional[float] = typer.Option(None, help="AdamW learning rate of the action head (default 1e-5)."),
    flow_steps: Optional[int] = typer.Option(None, help="Denoising steps (default: the policy's)."),
    state_stride: Optional[int] = typer.Option(None, help="Use every n-th frame as a state (default 1)."),
    lambda_sub: Optional[float] = typer.Option(None, help="Reward weight of E_sub (default 0.3)."),
    lambda_goal: Optional[float] = typer.Option(None, help="Reward weight of E_goal (default 0.4)."),
    alpha: Optional[float] = typer.Option(None, help="Reward weight of the expert deviation D (default 0.3)."),
    device: Optional[str] = typer.Option(None, help="torch device (auto, cpu, cuda)."),
    seed: Optional[int] = typer.Option(None, help="Random seed."),
    save_every: Optional[int] = typer.Option(
        None, min=0, help="Checkpoint (with a resumable train state) every N steps (default 0: at the end only)."
    ),
    latent_cache: Optional[str] = typer.Option(
        None,
        help="Directory of cached V-JEPA2 encodings (the world model's --cache-dir): frames encoded once, reused; "
        "keyed by encoder fingerprint, so another encoder never reads them.",
    ),
    resume: bool = typer.Option(
        False,
        help="Continue the GRPO run saved in --out up to --steps (same --init, --world-model and options; "
        "an interrupted-and-resumed run equals an uninterrupted one).",
    ),
) -> None:
    """Offline GRPO of the action head against the world model's subgoal reward, or the sim's own outcome
    (--reward sim); torchrun for DDP."""
    from atomvla_core.train.grpo import run_grpo_training

    try:
        res = run_grpo_training(
            init,
            world_model,
            out,
            steps,
            dataset=dataset,
            synthetic=synthetic,
            synthetic_episodes=episodes,
            reward=reward,
            states_per_step=states_per_step,
            num_candidates=candidates,
            noise_level=noise_level,
            kl_weight=kl_weight,
            lr=lr,
            num_flow_steps=flow_steps,
            state_stride=state_stride,
            lambda_sub=lambda_sub,
            lambda_goal=lambda_goal,
            alpha=alpha,
            device=device,
            seed=seed,
            save_every=save_every,
            latent_cache=latent_cache,
            resume=resume,
        )
    except (ValueError, FileNotFoundError, KeyError) as e:
        raise UserError(str(e)) from None
    if res.checkpoint is not None and res.history:
        first, last = res.history[0], res.history[-1]
        typer.echo(
            f"grpo -> {res.checkpoint}: mean reward {first['reward_mean']:.4f} -> {last['reward_mean']:.4f}, "
            f"KL {last['kl']:.4g}"
        )
