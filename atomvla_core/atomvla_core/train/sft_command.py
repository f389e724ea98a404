"""`atomvla train sft`: options -> configs -> episodes -> train_sft, and a one-line summary."""

from __future__ import annotations

from pathlib import Path

from atomvla_core.model.config import get_policy_config
from atomvla_core.train.sft import SFTConfig, SFTResult, train_sft


def training_data(episodes, dataset: Path | None) -> dict:
    """config.json's "training_data": task, layout seeds, perturbations (eval sim checks overlap)."""
    from atomvla_core.data.provenance import summarize_training_data

    if dataset is None:  # generated toy episodes: no sim layouts to overlap with
        return {"episodes": len(episodes), "sources": ["synthetic"]}
    return {
        **summarize_training_data(e.meta.get("provenance") for e in episodes),
        "dataset": str(Path(dataset).resolve()),
    }


def sft_command(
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
    result = train_sft(
        policy_config,
        episodes,
        out,
        cfg,
        resume=resume,
        overwrite=overwrite,
        provenance=training_data(episodes, dataset),
    )
    if not result.losses:
        return result, f"sft: {out} is already at step {result.end_step}; nothing trained"
    frames = sum(len(e) for e in episodes)
    return result, (
        f"sft -> {result.checkpoint}: steps {result.start_step}..{result.end_step} on {len(episodes)} "
        f"episodes ({frames} frames), loss {result.losses[0]:.4f} -> {result.losses[-1]:.4f}"
    )
