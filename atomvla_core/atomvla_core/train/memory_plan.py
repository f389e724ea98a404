"""Memory per GPU of SFT for a policy config, DDP vs FSDP2, from the model itself (`atomvla train plan`).

Nothing here is typed in by hand: parameter counts come from the meta-device model
(model/info.py), the largest FSDP unit from the same shard_units() the trainer wraps, and the
activations from autograd's saved tensors of one real layer forward of each kind (text decoder
layer and DiT block on the meta device, a vision block on the CPU because its attention reads
cu_seqlens' values), at the config's sequence lengths, per sample. The rules:

  DDP (bf16 autocast, fp32 master weights): every GPU holds fp32 parameters (4 B/param), fp32
      gradients (4 B) and AdamW's two fp32 moments (8 B) of everything trainable.
  FSDP2 (MixedPrecisionPolicy bf16 params, fp32 reduce): the 16 B/param are sharded over the N
      GPUs, plus the unsharded bf16 copy of the units in flight (the one computing and the one
      prefetched: 2 x 2 B x the largest unit) and its fp32 gradient before reduce-scatter (4 B).
  Activations, micro-batch b: without checkpointing every layer's saved tensors; with it (the
      trainer's --gradient-checkpointing, which recomputes the backbone) each backbone layer keeps
      only its input (bf16), plus one layer's saved tensors while it is recomputed; the DiT head
      keeps all of its own.
Not counted: the CUDA context and allocator fragmentation (~1-3 GiB on an H100), temporary
buffers of single kernels. Treat the totals as lower bounds to compare layouts, and measure on
the GPU (docs/training.md says which figures are still missing).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from atomvla_core.model.config import PolicyConfig

GiB = 2**30
TEXT_TOKENS = 48  # instruction + subtask + template tokens, a typical prompt of the demos


@dataclass(frozen=True)
class Activations:
    """Saved bytes per sample: per layer of each stack, and the stacks' layer counts and input widths."""

    per_layer: dict[str, int]  # stack -> bytes saved by one layer's forward, one sample
    layers: dict[str, int]  # stack -> number of layers
    input_bytes: dict[str, int]  # stack -> bytes of one layer's input, one sample (bf16)

    def total(self, batch: int, checkpointing: bool, checkpointed: Sequence[str] = ("text", "vision")) -> int:
        """Bytes for `batch` samples; `checkpointed`: the stacks the trainer recomputes (the
        backbone's, with --gradient-checkpointing; the DiT head keeps its activations)."""
        full = {k: self.per_layer[k] * self.layers[k] for k in self.per_layer}
        if not checkpointing:
            return batch * sum(full.values())
        kept = sum(self.input_bytes[k] * self.layers[k] if k in checkpointed else full[k] for k in full)
        return batch * (kept + max(self.per_layer[k] for k in checkpointed))


def saved_bytes(fn: Callable[[], object], exclude: Sequence[torch.Tensor]) -> int:
    """Bytes of the tensors autograd saves for backward while running fn(), parameters excluded,
    each tensor counted once."""
    skip = {id(p) for p in exclude}
    seen: dict[int, torch.Tensor] = {}

    def pack(t: torch.Tensor) -> torch.Tensor:
        base = t._base
        if id(t) in skip or (base is not None and id(base) in skip):
            return t
        seen.setdefault(id(t), t)
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        fn()
    return sum(t.numel() * t.element_size() for t in seen.values())


def sequence_lengths(config: PolicyConfig) -> dict[str, int]:
    b = config.backbone
    vc = b.vlm_config["vision_config"]
    merge = int(vc.get("spatial_merge_size", 1)) ** 2
    cams = len(b.cameras)
    return {
        "vision": cams * b.tokens_per_image * merge,  # patches before the merger, all cameras
        "text": cams * b.tokens_per_image + TEXT_TOKENS,
        "head": config.head.chunk_size,
    }


def measure_activations(config: PolicyConfig, policy) -> Activations:
    """One layer of each stack, batch 1, bf16 inputs, the config's sequence lengths."""
    seq = sequence_lengths(config)
    vlm, head = policy.backbone.vlm, policy.head
    lm = vlm.language_model
    h = lm.config.hidden_size
    per_layer, input_bytes = {}, {}

    # text decoder layer on the meta device
    layer = lm.layers[0].to(torch.bfloat16)
    with torch.device("meta"):
        x = torch.randn(1, seq["text"], h, dtype=torch.bfloat16, requires_grad=True)
        pos = torch.arange(seq["text"])[None].expand(3, 1, seq["text"])
        cos, sin = lm.rotary_emb(x, pos)
    per_layer["text"] = saved_bytes(
        lambda: layer(x, position_embeddings=(cos, sin), attention_mask=None), list(layer.parameters())
    )
    input_bytes["text"] = seq["text"] * h * 2

    # vision block: real tensors on the CPU (its attention splits by cu_seqlens' values)
    vblock_meta = vlm.visual.blocks[0]
    vblock = type(vblock_meta)(vlm.config.vision_config).to(torch.bfloat16)
    hv = vlm.config.vision_config.hidden_size
    head_dim = hv // vlm.config.vision_config.num_heads
    n = seq["vision"]
    xv = torch.randn(n, hv, dtype=torch.bfloat16, requires_grad=True)
    cu = torch.tensor([0, n], dtype=torch.int32)
    emb = torch.zeros(n, head_dim, dtype=torch.bfloat16)
    per_layer["vision"] = saved_bytes(
        lambda: vblock(xv, cu_seqlens=cu, position_embeddings=(emb.cos(), emb.sin())), list(vblock.parameters())
    )
    input_bytes["vision"] = n * hv * 2

    # DiT block on the meta device: chunk tokens attending to the backbone's context
    block = head.blocks[0].to(torch.bfloat16)
    w = config.head.width
    with torch.device("meta"):
        xa = torch.randn(1, seq["head"], w, dtype=torch.bfloat16, requires_grad=True)
        c = torch.randn(1, w, dtype=torch.bfloat16)
        ctx = torch.randn(1, seq["text"], w, dtype=torch.bfloat16)
        mask = torch.ones(1, seq["text"], dtype=torch.bool)
    per_layer["head"] = saved_bytes(lambda: block(xa, c, ctx, mask), list(block.parameters()))
    input_bytes["head"] = seq["head"] * w * 2
    layers = {"text": len(lm.layers), "vision": len(vlm.visual.blocks), "head": len(head.blocks)}
    return Activations(per_layer, layers, input_bytes)


@dataclass(frozen=True)
class PlanRow:
    strategy: str
    gpus: int
    checkpointing: bool
    parameters: int  # bytes per GPU
    gradients: int
    optimizer: int
    in_flight: int  # FSDP: unsharded units being computed / prefetched
    activations: int

    @property
    def total(self) -> int:
        return self.parameters + self.gradients + self.optimizer + self.in_flight + self.activations


def plan(
    config: PolicyConfig, batch: int = 8, gpus: Sequence[int] = (1, 8, 16), checkpointing: Sequence[bool] = (True,)
) -> tuple[list[PlanRow], dict]:
    from atomvla_core.model.info import meta_policy
    from atomvla_core.train.distributed import shard_units

    policy = meta_policy(config)
    total = sum(p.numel() for p in policy.parameters())
    trainable = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    frozen = total - trainable
    unit = max(sum(p.numel() for p in u.parameters()) for u in shard_units(policy))
    act = measure_activations(config, policy)
    rows = []
    for n in gpus:
        for ckpt in checkpointing:
            a = act.total(batch, ckpt)
            rows.append(PlanRow("ddp", n, ckpt, 4 * trainable + 2 * frozen, 4 * trainable, 8 * trainable, 0, a))
            rows.append(
                PlanRow(
                    "fsdp",
                    n,
                    ckpt,
                    (4 * trainable + 2 * frozen) // n,
                    4 * trainable // n,
                    8 * trainable // n,
                    2 * 2 * unit + 4 * unit,
                    a,
                )
            )
    facts = {
        "parameters": total,
        "trainable": trainable,
        "largest_unit": unit,
        "sequence": sequence_lengths(config),
        "activations_per_layer_per_sample": act.per_layer,
        "layers": act.layers,
        "batch": batch,
    }
    return rows, facts


def markdown(config_name: str, rows: list[PlanRow], facts: dict, gpu_gib: float = 80.0) -> str:
    """The table docs/training.md carries (tests regenerate it and compare)."""
    from atomvla_core.model.info import format_bytes

    seq = facts["sequence"]
    act = facts["activations_per_layer_per_sample"]
    lines = [
        f"Config `{config_name}`: {facts['parameters']:,} parameters ({facts['trainable']:,} trainable), "
        f"largest FSDP unit {facts['largest_unit']:,}; per sample {seq['vision']} vision patches, "
        f"{seq['text']} text tokens, {seq['head']} action tokens; saved activations per layer and sample: "
        + ", ".join(f"{k} {v / 2**20:.1f} MiB x {facts['layers'][k]}" for k, v in act.items())
        + f". Micro-batch {facts['batch']} per GPU.",
        "",
        "| strategy | GPUs | act. ckpt | params | grads | AdamW | FSDP in flight | activations | total / GPU "
        f"| fits {gpu_gib:g} GB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [r.parameters, r.gradients, r.optimizer, r.in_flight, r.activations, r.total]
        lines.append(
            f"| {r.strategy} | {r.gpus} | {'yes' if r.checkpointing else 'no'} | "
            + " | ".join(format_bytes(c) for c in cells)
            + f" | {'yes' if r.total < gpu_gib * 1e9 * 0.9 else 'no'} |"
        )
    return "\n".join(lines) + "\n"
