"""Parameter counts per module and memory figures (`atomvla model info`), built on the meta device."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from atomvla_core.model.config import PolicyConfig, get_policy_config


@dataclass
class ModuleCount:
    name: str
    parameters: int
    trainable: int


def _count(m: nn.Module) -> tuple[int, int]:
    return sum(p.numel() for p in m.parameters()), sum(p.numel() for p in m.parameters() if p.requires_grad)


def meta_policy(config: PolicyConfig):
    """The policy with no storage (shapes only): any size builds in well under a second."""
    from atomvla_core.model.policy import AtomVLAPolicy

    with torch.device("meta"):
        return AtomVLAPolicy.build(config.replace(**{"backbone.weights_dir": None}), pretrained=False)


def parameter_table(policy) -> list[ModuleCount]:
    vlm, head = policy.backbone.vlm, policy.head
    lm = vlm.language_model
    rows = [
        ("backbone", policy.backbone),
        ("backbone.visual", vlm.visual),
        ("backbone.visual.blocks", vlm.visual.blocks),
        ("backbone.visual.mergers", nn.ModuleList([vlm.visual.merger, *vlm.visual.deepstack_merger_list])),
        ("backbone.language_model", lm),
        ("backbone.language_model.embed_tokens", lm.embed_tokens),
        ("backbone.language_model.layers", lm.layers),
        ("head", head),
        ("head.blocks", head.blocks),
        (
            "head.embeddings+io",
            nn.ModuleList(
                [
                    head.action_in,
                    head.time_mlp,
                    head.state_mlp,
                    head.context_norm,
                    head.context_proj,
                    head.final_modulation,
                    head.action_out,
                ]
            ),
        ),
        ("total", policy),
    ]
    out = []
    for name, m in rows:
        n, t = _count(m)
        if name == "head.embeddings+io":
            n, t = n + head.position.numel(), t + head.position.numel()
        out.append(ModuleCount(name, n, t))
    return out


def memory_figures(policy) -> dict[str, int]:
    """Bytes: weights in bf16 / fp32, and AdamW training state for the trainable part (fp32 weights,
    grads, two moments = 16 bytes per trainable parameter; activations not included)."""
    total, trainable = _count(policy)
    return {
        "weights_bf16": 2 * total,
        "weights_fp32": 4 * total,
        "adamw_train_state_fp32": 16 * trainable,
        "frozen_weights_bf16": 2 * (total - trainable),
    }


def format_bytes(n: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.2f} {unit}"
    return f"{n} B"


def describe(config_name: str | None = None, checkpoint: str | Path | None = None) -> list[str]:
    """The lines `atomvla model info` prints."""
    if (config_name is None) == (checkpoint is None):
        raise ValueError("give exactly one of --config NAME or --checkpoint CKPT")
    if checkpoint is not None:
        from atomvla_core.model.checkpoint import read_checkpoint_config, refuse_pickles

        refuse_pickles(checkpoint)
        config, meta = read_checkpoint_config(checkpoint)
        source = f"checkpoint {checkpoint} (trained steps: {meta.get('trained_steps', '?')})"
    else:
        config = get_policy_config(config_name)
        source = f"config {config_name!r}"
    policy = meta_policy(config)
    b, h = config.backbone, config.head
    lines = [
        f"AtomVLA policy, {source}",
        f"  backbone: Qwen3-VL, {b.vlm_config['text_config']['num_hidden_layers']} text layers x "
        f"{b.hidden_size}, vision depth {b.vlm_config['vision_config']['depth']}; features from "
        f"{'the last layer' if b.feature_layer is None else f'layer {b.feature_layer}'}; "
        f"{'trainable' if b.trainable else 'frozen'}",
        f"  inputs: cameras {', '.join(b.cameras)} at {b.image_size[0]}x{b.image_size[1]} "
        f"({b.tokens_per_image} tokens each), mode {b.input_mode}",
        f"  head: DiT {h.depth} blocks x {h.width} ({h.num_heads} heads), chunk {h.chunk_size} x {h.action_dim}; "
        f"K = {config.flow.num_steps} Euler steps",
        f"  {'module':<38}{'parameters':>16}{'trainable':>16}",
    ]
    for row in parameter_table(policy):
        lines.append(f"  {row.name:<38}{row.parameters:>16,}{row.trainable:>16,}")
    for k, v in memory_figures(policy).items():
        lines.append(f"  {k:<38}{format_bytes(v):>16}")
    return lines
