"""Two of Qwen3-VL's vision ops restated as the same function with fewer, larger kernels.

transformers' vision tower (with sdpa) runs attention once per image in a Python loop over the
cu_seqlens segments, and embeds patches with a Conv3d whose kernel equals its stride and its
input, i.e. a linear map. Our images are all resized to one size, so every segment has the same
length: one batched attention call computes each image's attention exactly as the loop does, and
the patch embedding is one matmul. Both cut SFT's step time on CPU (benchmarks/train_throughput.py)
and keep the module's parameters, so checkpoints and pretrained weights are unchanged. Images of
different sizes fall back to transformers' own forward.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from transformers.models.qwen3_vl.modeling_qwen3_vl import (
    Qwen3VLVisionAttention,
    Qwen3VLVisionPatchEmbed,
    apply_rotary_pos_emb_vision,
)


class LinearPatchEmbed(Qwen3VLVisionPatchEmbed):
    def forward(self, hidden_states: torch.Tensor) -> torch.Tensor:
        w = self.proj.weight  # (embed_dim, C, T, P, P): kernel = stride = input, so a linear map
        x = hidden_states.reshape(-1, w[0].numel()).to(dtype=w.dtype)
        return F.linear(x, w.reshape(w.shape[0], -1), self.proj.bias)


class BatchedVisionAttention(Qwen3VLVisionAttention):
    def forward(
        self,
        hidden_states: torch.Tensor,
        cu_seqlens: torch.Tensor,
        position_embeddings: tuple[torch.Tensor, torch.Tensor] | None = None,
        max_seqlen: int | None = None,
        **kwargs,
    ) -> torch.Tensor:
        lengths = cu_seqlens[1:] - cu_seqlens[:-1]
        if (
            self.config._attn_implementation not in ("sdpa", "eager")
            or position_embeddings is None
            or lengths.numel() < 2
            or not bool((lengths == lengths[0]).all())
        ):
            return super().forward(hidden_states, cu_seqlens, position_embeddings, max_seqlen, **kwargs)
        n, length = lengths.numel(), int(lengths[0])
        S = hidden_states.shape[0]
        q, k, v = self.qkv(hidden_states).reshape(S, 3, self.num_heads, -1).permute(1, 0, 2, 3).unbind(0)
        cos, sin = position_embeddings
        q, k = apply_rotary_pos_emb_vision(q, k, cos, sin)
        q, k, v = (t.reshape(n, length, self.num_heads, -1).transpose(1, 2) for t in (q, k, v))
        dropout = self.attention_dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout, scale=self.scaling)
        return self.proj(y.transpose(1, 2).reshape(S, -1))


def install(vlm: nn.Module) -> int:
    """Give every vision attention and patch embedding of a Qwen3VLModel the classes above (same
    parameters and state dict; flash attention and unequal images take transformers' own path).
    Returns how many modules changed."""
    changed = 0
    for m in vlm.modules():
        if type(m) is Qwen3VLVisionPatchEmbed:
            m.__class__ = LinearPatchEmbed
            changed += 1
        elif type(m) is Qwen3VLVisionAttention:
            m.__class__ = BatchedVisionAttention
            changed += 1
    return changed


def uninstall(vlm: nn.Module) -> int:
    """transformers' own classes back (the benchmark's "before" row, the tests' reference)."""
    changed = 0
    for m in vlm.modules():
        if type(m) is LinearPatchEmbed:
            m.__class__ = Qwen3VLVisionPatchEmbed  # type: ignore[assignment]
            changed += 1
        elif type(m) is BatchedVisionAttention:
            m.__class__ = Qwen3VLVisionAttention  # type: ignore[assignment]
            changed += 1
    return changed
