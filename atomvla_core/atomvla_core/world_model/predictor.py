"""W_theta: the action-conditioned latent predictor in the V-JEPA 2-AC design.

Per time step j the input is one token block [action token, state token, frame tokens z_j];
attention is block-causal (a token sees every token of its own and earlier blocks), and the
outputs at the frame-token positions of block j predict the frame tokens of step j+1.

How a policy chunk maps onto time steps (our choice). The policy emits N actions at the policy
rate (N = 10 on the R1 Lite), and the reward needs z_hat_{t+N}. Rolling all N actions one per
block would take N sequential forwards per candidate and predict latents 1 frame apart, which
barely differ. Instead the chunk is sub-sampled into M = num_blocks time blocks of g = N / M
consecutive actions: the action token of block j embeds the g actions a_{t+jg .. t+(j+1)g-1}
(flattened), and block j's frame tokens are z_{t+jg}. Teacher forcing feeds the encoded frames
z_t, z_{t+g}, ..., z_{t+(M-1)g} and predicts z_{t+g}, ..., z_{t+N}; the rollout starts from z_t
only and feeds its own predictions back, so its last output is z_hat_{t+N} = W(J(O_t), a_{t:t+N}).
M = 2 (tiny) or 5 (paper scale: blocks 2 frames apart, close to V-JEPA 2-AC's 4 fps step at a
~10 Hz policy rate).

State tokens. For block 0 it is the measured state s_t. For a candidate chunk the future state
is unknown, so block j > 0 uses a_{t+jg-1}, the joint target the previous block ended on (actions
are absolute joint targets that the robot tracks closely). The same rule is used when training,
so training and scoring see the same inputs. States and actions enter in normalised joint units
((q - mean) / std of the training data). Positions: learned spatial embeddings for the frame
tokens and learned per-block time embeddings (V-JEPA 2-AC uses 3-D RoPE; learned embeddings are
equivalent for a fixed token grid and a fixed number of blocks). The output is residual,
z_hat_{j+1} = z_j + out(h_j), with `out` zero-initialised: training starts from "nothing
changes" (the copy baseline) and only has to learn what the actions change.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from atomvla_core.world_model.config import PredictorConfig


class _Block(nn.Module):
    """Pre-norm transformer block; attention through SDPA with an explicit boolean mask."""

    def __init__(self, width: int, heads: int, mlp_ratio: float, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))
        self.dropout = dropout

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        B, L, W = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(B, L, 3, self.heads, W // self.heads).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0)
        x = x + self.proj(a.transpose(1, 2).reshape(B, L, W))
        return x + self.mlp(self.norm2(x))


def block_causal_mask(num_blocks: int, block_size: int, device: torch.device | None = None) -> torch.Tensor:
    """(L, L) bool, True = may attend: token i sees token j iff block(j) <= block(i)."""
    b = torch.arange(num_blocks * block_size, device=device) // block_size
    return b[None, :] <= b[:, None]


class ActionConditionedPredictor(nn.Module):
    def __init__(self, cfg: PredictorConfig, latent_dim: int, tokens_per_frame: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.latent_dim = latent_dim
        self.tokens_per_frame = tokens_per_frame
        W = cfg.width
        self.frame_in = nn.Linear(latent_dim, W)
        self.action_in = nn.Linear(cfg.block_len * cfg.action_dim, W)
        self.state_in = nn.Linear(cfg.action_dim, W)
        self.pos_frame = nn.Parameter(torch.zeros(1, 1, tokens_per_frame, W))
        self.pos_time = nn.Parameter(torch.zeros(1, cfg.num_blocks, 1, W))
        self.pos_action = nn.Parameter(torch.zeros(1, 1, 1, W))
        self.pos_state = nn.Parameter(torch.zeros(1, 1, 1, W))
        for p in (self.pos_frame, self.pos_time, self.pos_action, self.pos_state):
            nn.init.trunc_normal_(p, std=0.02)
        self.blocks = nn.ModuleList([_Block(W, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.depth)])
        self.norm = nn.LayerNorm(W)
        self.out = nn.Linear(W, latent_dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    # ---- inputs -------------------------------------------------------------------------------
    def split_chunk(self, state: torch.Tensor, chunk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised s_t (B, A) and chunk (B, N, A) -> per-block actions (B, M, g*A) and states (B, M, A)."""
        c = self.cfg
        if chunk.shape[1:] != (c.horizon, c.action_dim):
            raise ValueError(
                f"world model expects chunks of shape (B, {c.horizon}, {c.action_dim}), got {tuple(chunk.shape)}; "
                f"train it with --horizon {chunk.shape[1]} to score this policy's chunks"
            )
        B, g = chunk.shape[0], c.block_len
        actions = chunk.reshape(B, c.num_blocks, g * c.action_dim)
        ends = chunk[:, g - 1 :: g][:, : c.num_blocks - 1]  # a_{t+jg-1}, j = 1..M-1
        states = torch.cat([state[:, None], ends], dim=1)
        return actions, states

    # ---- forward ------------------------------------------------------------------------------
    def forward(self, frames: torch.Tensor, actions: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """Teacher forcing over m <= M blocks.
        frames (B, m, P, D), actions (B, m, g*A), states (B, m, A) -> predicted next frames (B, m, P, D)."""
        B, m, P, _ = frames.shape
        if P != self.tokens_per_frame:
            raise ValueError(f"predictor built for {self.tokens_per_frame} tokens per frame, got {P}")
        f = self.frame_in(frames) + self.pos_frame
        a = self.action_in(actions)[:, :, None] + self.pos_action
        s = self.state_in(states)[:, :, None] + self.pos_state
        x = torch.cat([a, s, f], dim=2) + self.pos_time[:, :m]  # (B, m, P+2, W)
        x = x.reshape(B, m * (P + 2), -1)
        mask = block_causal_mask(m, P + 2, x.device)
        for blk in self.blocks:
            x = blk(x, mask)
        x = self.norm(x).view(B, m, P + 2, -1)[:, :, 2:]
        return frames + self.out(x)

    def rollout(
        self, z0: torch.Tensor, actions: torch.Tensor, states: torch.Tensor, first: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Autoregressive: z0 (B, P, D) + all M blocks -> predictions for blocks 1..M (B, M, P, D).
        `first`: the block-0 prediction if already computed (it equals teacher forcing's block 0,
        which sees the same z0, a_0, s_0), saving one forward."""
        frames = z0[:, None]
        preds = []
        for j in range(self.cfg.num_blocks):
            if j == 0 and first is not None:
                nxt = first
            else:
                nxt = self.forward(frames, actions[:, : j + 1], states[:, : j + 1])[:, -1]
            preds.append(nxt)
            if j + 1 < self.cfg.num_blocks:
                frames = torch.cat([frames, nxt[:, None]], dim=1)
        return torch.stack(preds, dim=1)

    def predict_end(self, z0: torch.Tensor, state: torch.Tensor, chunk: torch.Tensor) -> torch.Tensor:
        """z_hat_{t+N} = W(J(O_t), a_{t:t+N}); normalised state (B, A) and chunk (B, N, A) -> (B, P, D)."""
        actions, states = self.split_chunk(state, chunk)
        return self.rollout(z0, actions, states)[:, -1]
