"""A readout of where the task's objects are, from the action head's context.

Why: the policy learned to find the cube (it grasps it) but placed it near where it picked it up,
whatever the bowl's position: the flow loss alone did not make it read the bowl from the image.
An auxiliary loss that asks a small readout to say where the bowl (and, before the grasp, the
cube) is on the table, from the same projected context tokens the DiT cross-attends to, makes
those tokens carry the objects' positions. Its targets come from the sim
layouts the demos were recorded on (train/object_targets.py), so it applies to sim demos only.
With head.object_inputs (train sft --object-conditioning) the probe also runs at inference and its
detached readout joins the head's conditioning (model/action_head.py): the context carries where
the bowl is, but the head did not place the cube there from cross-attention alone.

Each object has a learned query that attends over the context (the head's context position
embeddings are part of it, so the attention weights can say where an object's tokens are), and a
linear layer over the queries' outputs reads each object's table (x, y) in the base frame, standardised by the training
set's mean and std (buffers, so a checkpoint's probe can be read back in metres).
"""

from __future__ import annotations

import torch
from torch import nn

from atomvla_core.model.action_head import Attention

NUM_OBJECTS = 2  # the task's target (the bowl) and the object it moves (the cube)
OBJECT_DIMS = 2 * NUM_OBJECTS  # (x, y) each: [target_x, target_y, object_x, object_y]


class ObjectProbe(nn.Module):
    mean: torch.Tensor  # buffers: (OBJECT_DIMS,) standardisation of the targets, metres
    std: torch.Tensor

    def __init__(self, width: int, num_heads: int) -> None:
        super().__init__()
        self.queries = nn.Parameter(torch.randn(1, NUM_OBJECTS, width) * 0.02)
        self.attn = Attention(width, num_heads)
        self.norm = nn.LayerNorm(width)
        self.out = nn.Linear(NUM_OBJECTS * width, OBJECT_DIMS)  # each object's own readout needs all queries' widths
        self.register_buffer("mean", torch.zeros(OBJECT_DIMS))
        self.register_buffer("std", torch.ones(OBJECT_DIMS))

    def set_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.mean.copy_(torch.as_tensor(mean, dtype=self.mean.dtype))
        self.std.copy_(torch.as_tensor(std, dtype=self.std.dtype).clamp_min(1e-3))

    def forward(self, context: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, L, width) projected context, (B, L) mask -> (B, OBJECT_DIMS) standardised positions."""
        q = self.queries.to(context.dtype).expand(context.shape[0], -1, -1)
        return self.out(self.norm(self.attn(q, context, mask)).flatten(1))

    def positions_m(self, context: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The readout in metres (base frame), for diagnostics."""
        return self(context, mask).float() * self.std + self.mean

    def loss(
        self, context: torch.Tensor, mask: torch.Tensor, targets: torch.Tensor, valid: torch.Tensor
    ) -> torch.Tensor:
        """Mean squared error over the valid entries, in standardised units (0 when none is valid)."""
        pred = self(context, mask).float()
        err = ((pred - (targets.to(pred.device).float() - self.mean) / self.std) ** 2) * valid.to(pred.device)
        return err.sum() / valid.sum().clamp_min(1)
