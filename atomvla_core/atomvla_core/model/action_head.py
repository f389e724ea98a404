"""The action expert A_phi(x_tau, tau; H_t, s_t): a Diffusion Transformer over the N action tokens.

Each block: self-attention among the action tokens, cross-attention to the backbone features H_t
(padding masked out), an MLP; every sub-layer is modulated adaLN-Zero style (shift, scale, gate)
by c = emb(tau) + emb(s_t). Gates and the output layer start at zero, so the untrained head
predicts v = 0 and each block starts as the identity (DiT's initialisation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from atomvla_core.model.config import ActionHeadConfig


def timestep_features(tau: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal features of tau in [0, 1] (scaled by 1000, as DiT does for its steps)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=tau.device, dtype=torch.float32) / half)
    args = (tau.float() * 1000.0)[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


OBJECT_FREQUENCIES = (
    0.25,
    0.5,
    1.0,
    2.0,
)  # cycles per standard deviation of the training positions (the probe errs by ~0.1-0.2 of one)
OBJECT_FEATURES = 1 + 2 * len(OBJECT_FREQUENCIES)  # per input: itself, then sin and cos at each frequency


def object_features(p: torch.Tensor) -> torch.Tensor:
    """(B, D) standardised positions -> (B, D * OBJECT_FEATURES) [p, sin 2 pi f p, cos 2 pi f p]."""
    f = torch.tensor(OBJECT_FREQUENCIES, dtype=torch.float32, device=p.device)
    angle = 2 * math.pi * p.float()[..., None] * f
    return torch.cat([p.float()[..., None], torch.sin(angle), torch.cos(angle)], dim=-1).flatten(-2)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class Attention(nn.Module):
    def __init__(self, width: int, num_heads: int, kv_width: int | None = None) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(kv_width or width, 2 * width)
        self.out = nn.Linear(width, width)

    def project_kv(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values (B, heads, L, W / heads) of a context."""
        B, L, _ = context.shape
        W, h = self.q.out_features, self.num_heads
        k, v = self.kv(context).view(B, L, 2, h, W // h).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(
        self,
        x: torch.Tensor,
        context: torch.Tensor | None,
        mask: torch.Tensor | None = None,
        kv: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """`kv`: project_kv(context) computed before (a context that stays the same over calls), for
        B rows or for B / r contexts each shared by r consecutive rows (HeadCache.repeat); `mask`
        has the contexts' batch size."""
        B, N, W = x.shape
        h = self.num_heads
        q = self.q(x).view(B, N, h, W // h).transpose(1, 2)
        if kv is None:
            assert context is not None
            kv = self.project_kv(context)
        k, v = kv
        G = k.shape[0]
        if B % G:
            raise ValueError(f"{B} query rows for {G} contexts: each context must serve the same number of rows")
        r = B // G
        if r > 1:
            # the r rows of one context as one query sequence: attention is per query, so this is the
            # same function as r copies of the keys/values, without materialising them (or their
            # gradients) r times
            q = q.reshape(G, r, h, N, W // h).transpose(1, 2).reshape(G, h, r * N, W // h)
        attn_mask = None if mask is None else mask[:, None, None, :]  # (G, 1, 1, L): True = attend
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)
        if r > 1:
            return self.out(y.reshape(G, h, r, N, W // h).permute(0, 2, 3, 1, 4).reshape(B, N, W))
        return self.out(y.transpose(1, 2).reshape(B, N, W))


class DiTBlock(nn.Module):
    def __init__(self, width: int, num_heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.self_attn = Attention(width, num_heads)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.cross_attn = Attention(width, num_heads)
        self.norm3 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, width))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 9 * width))
        nn.init.zeros_(self.modulation[1].weight)
        nn.init.zeros_(self.modulation[1].bias)

    def forward(
        self,
        x: torch.Tensor,
        c: torch.Tensor,
        context: torch.Tensor | None,
        mask: torch.Tensor,
        kv: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        s1, m1, g1, s2, m2, g2, s3, m3, g3 = self.modulation(c).chunk(9, dim=-1)
        h = modulate(self.norm1(x), s1, m1)
        x = x + g1[:, None] * self.self_attn(h, h)
        x = x + g2[:, None] * self.cross_attn(modulate(self.norm2(x), s2, m2), context, mask, kv)
        x = x + g3[:, None] * self.mlp(modulate(self.norm3(x), s3, m3))
        return x


@dataclass
class HeadCache:
    """What stays the same over the denoising steps of one batch of observations (DiTActionHead.cache):
    every block's cross-attention keys and values, the state (and object) embeddings. The steps
    then compute exactly what forward() computes, without re-projecting the context each step."""

    kv: list[tuple[torch.Tensor, torch.Tensor]]  # per block, one (keys, values) per observation
    mask: torch.Tensor  # (observations, L)
    state_embedding: torch.Tensor  # one row per chunk
    object_embedding: torch.Tensor | None

    def repeat(self, k: int) -> "HeadCache":
        """Each observation for k chunks in a row, the function repeat_interleave(k) of the inputs
        gives. The keys, values and mask stay one per observation (the cross-attention folds an
        observation's k chunks into one query sequence); the per-chunk embeddings are repeated."""
        r = lambda t: t.repeat_interleave(k, dim=0)  # noqa: E731
        return HeadCache(
            self.kv,
            self.mask,
            r(self.state_embedding),
            None if self.object_embedding is None else r(self.object_embedding),
        )


class DiTActionHead(nn.Module):
    def __init__(self, config: ActionHeadConfig, context_dim: int) -> None:
        super().__init__()
        self.config = config
        w = config.width
        self.action_in = nn.Linear(config.action_dim, w)
        self.position = nn.Parameter(torch.zeros(1, config.chunk_size, w))
        nn.init.normal_(self.position, std=0.02)
        self.time_mlp = nn.Sequential(nn.Linear(config.time_embed_dim, w), nn.SiLU(), nn.Linear(w, w))
        self.state_mlp = nn.Sequential(nn.Linear(config.state_dim, w), nn.SiLU(), nn.Linear(w, w))
        # object-position estimate -> c: fixed Fourier features (so one layer can draw sharp maps
        # from a position) into a zero-initialised linear layer, so a head warm-started from one
        # without it computes the same function
        self.object_in = nn.Linear(config.object_inputs * OBJECT_FEATURES, w) if config.object_inputs else None
        if self.object_in is not None:
            nn.init.zeros_(self.object_in.weight)
            nn.init.zeros_(self.object_in.bias)
        self.context_norm = nn.LayerNorm(context_dim)
        self.context_proj = nn.Linear(context_dim, w)
        # zero-initialised: a head warm-started from one without them computes the same function
        self.context_position = (
            nn.Parameter(torch.zeros(1, config.context_positions, w)) if config.context_positions else None
        )
        self.blocks = nn.ModuleList(DiTBlock(w, config.num_heads, config.mlp_ratio) for _ in range(config.depth))
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(w, 2 * w))
        self.action_out = nn.Linear(w, config.action_dim)
        for lin in (self.final_modulation[1], self.action_out):
            nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)

    def project_context(self, features: torch.Tensor) -> torch.Tensor:
        """H_t (B, L, D_vlm) -> the keys/values width of the head; cacheable per observation."""
        ctx = self.context_proj(self.context_norm(features))
        if self.context_position is not None:
            n = min(ctx.shape[1], self.context_position.shape[1])
            ctx = torch.cat([ctx[:, :n] + self.context_position[:, :n].to(ctx.dtype), ctx[:, n:]], dim=1)
        return ctx

    def _object_embedding(self, objects: torch.Tensor | None) -> torch.Tensor | None:
        if self.object_in is None:
            return None
        if objects is None or objects.shape[-1] != self.config.object_inputs:
            got = None if objects is None else tuple(objects.shape)
            raise ValueError(f"this head is conditioned on {self.config.object_inputs} object inputs, got {got}")
        return self.object_in(object_features(objects).to(self.action_in.weight.dtype))

    def cache(
        self,
        context: torch.Tensor,
        context_mask: torch.Tensor,
        state: torch.Tensor,
        objects: torch.Tensor | None = None,
    ) -> HeadCache:
        """The per-observation part of forward() (arguments as there), for forward_cached()."""
        dtype = self.action_in.weight.dtype
        context = context.to(dtype)
        return HeadCache(
            [blk.cross_attn.project_kv(context) for blk in self.blocks],  # type: ignore[union-attr,operator]
            context_mask,
            self.state_mlp(state.to(dtype)),
            self._object_embedding(objects),
        )

    def forward_cached(self, x: torch.Tensor, tau: torch.Tensor, cache: HeadCache) -> torch.Tensor:
        """forward(x, tau, state, context, context_mask, objects) from cache(context, ...): the same values."""
        return self._run(x, tau, cache.state_embedding, cache.object_embedding, None, cache.mask, cache.kv)

    def forward(
        self,
        x: torch.Tensor,  # (B, N, action_dim) noisy chunk x_tau (normalised units)
        tau: torch.Tensor,  # (B,) flow time in [0, 1]
        state: torch.Tensor,  # (B, state_dim) normalised s_t
        context: torch.Tensor,  # (B, L, width) projected H_t (project_context)
        context_mask: torch.Tensor,  # (B, L) bool
        objects: torch.Tensor | None = None,  # (B, object_inputs) standardised positions, if built with them
    ) -> torch.Tensor:
        dtype = self.action_in.weight.dtype
        return self._run(
            x, tau, self.state_mlp(state.to(dtype)), self._object_embedding(objects), context.to(dtype), context_mask
        )

    def _run(
        self,
        x: torch.Tensor,
        tau: torch.Tensor,
        state_embedding: torch.Tensor,
        object_embedding: torch.Tensor | None,
        context: torch.Tensor | None,
        context_mask: torch.Tensor,
        kv: list[tuple[torch.Tensor, torch.Tensor]] | None = None,
    ) -> torch.Tensor:
        N = x.shape[1]
        if N != self.config.chunk_size:
            raise ValueError(f"chunk of {N} steps, the head was built for {self.config.chunk_size}")
        dtype = self.action_in.weight.dtype
        c = self.time_mlp(timestep_features(tau, self.config.time_embed_dim).to(dtype)) + state_embedding
        if object_embedding is not None:
            c = c + object_embedding
        h = self.action_in(x.to(dtype)) + self.position
        for i, block in enumerate(self.blocks):
            h = block(h, c, context, context_mask, None if kv is None else kv[i])
        shift, scale = self.final_modulation(c).chunk(2, dim=-1)
        return self.action_out(modulate(self.final_norm(h), shift, scale))
