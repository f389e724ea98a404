"""The training fast paths compute the functions they replace: the DiT head's cross-attention
folding an observation's R chunks into one query sequence (HeadCache.repeat), and the vision
tower's batched attention and linear patch embedding (model/vision_fast_paths.py)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from transformers.models.qwen3_vl.modeling_qwen3_vl import Qwen3VLVisionAttention, Qwen3VLVisionPatchEmbed

from atomvla_core.model import vision_fast_paths
from atomvla_core.model.action_head import DiTActionHead
from atomvla_core.model.config import ActionHeadConfig, get_policy_config
from atomvla_core.model.policy import AtomVLAPolicy


def _close(a: torch.Tensor, b: torch.Tensor, name: str) -> None:
    """Equal up to float32 round-off of sums taken in another order (relative to the tensor's scale)."""
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * max(1.0, b.abs().max().item()), msg=name)


def _head(seed: int) -> DiTActionHead:
    torch.manual_seed(seed)
    head = DiTActionHead(
        ActionHeadConfig(width=32, depth=2, num_heads=4, chunk_size=5, time_embed_dim=16), context_dim=24
    )
    for p in head.parameters():  # away from the adaLN-Zero init, so every input matters
        torch.nn.init.normal_(p, std=0.2)
    return head


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**16), B=st.integers(1, 3), R=st.integers(1, 5), L=st.integers(1, 9))
def test_folded_cross_attention_equals_repeated_keys_and_values(seed, B, R, L):
    head = _head(seed)
    g = torch.Generator().manual_seed(seed)
    ctx = torch.randn(B, L, 24, generator=g)
    mask = torch.rand(B, L, generator=g) > 0.3
    mask[:, 0] = True
    state = torch.randn(B, 14, generator=g)
    x = torch.randn(B * R, 5, 14, generator=g)
    tau = torch.rand(B * R, generator=g)

    def run(folded: bool):
        head.zero_grad(set_to_none=True)
        projected = head.project_context(ctx)
        if folded:
            cache = head.cache(projected, mask, state).repeat(R)
            assert cache.kv[0][0].shape[0] == B  # keys/values stay one per observation
            v = head.forward_cached(x, tau, cache)
        else:
            rep = lambda t: t.repeat_interleave(R, dim=0)  # noqa: E731
            v = head(x, tau, rep(state), rep(projected), rep(mask))
        (v * torch.linspace(-1, 1, v.numel()).view_as(v)).sum().backward()
        return v.detach(), {n: p.grad.clone() for n, p in head.named_parameters() if p.grad is not None}

    v_fold, g_fold = run(True)
    v_rep, g_rep = run(False)
    _close(v_fold, v_rep, "velocity")
    assert g_fold.keys() == g_rep.keys() and "blocks.0.cross_attn.kv.weight" in g_fold
    for name in g_rep:
        _close(g_fold[name], g_rep[name], name)
    assert v_fold.abs().max() > 0


def test_cross_attention_rejects_rows_that_do_not_share_contexts_evenly():
    head = _head(0)
    cache = head.cache(
        head.project_context(torch.randn(2, 3, 24)), torch.ones(2, 3, dtype=torch.bool), torch.zeros(2, 14)
    )
    cache.state_embedding = cache.state_embedding[[0, 0, 1]]  # 3 rows for 2 contexts
    with pytest.raises(ValueError, match="3 query rows for 2 contexts"):
        head.forward_cached(torch.zeros(3, 5, 14), torch.rand(3), cache)


def _original(backbone):
    """A copy of the backbone with transformers' own vision classes back."""
    ref = copy.deepcopy(backbone)
    assert vision_fast_paths.uninstall(ref.vlm) > 0
    return ref


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    return AtomVLAPolicy.build(get_policy_config("tiny")).train()


def test_vision_fast_paths_are_installed_and_compute_transformers_function(policy):
    kinds = {type(m) for m in policy.backbone.vlm.modules()}
    assert vision_fast_paths.BatchedVisionAttention in kinds and vision_fast_paths.LinearPatchEmbed in kinds
    assert Qwen3VLVisionAttention not in kinds and Qwen3VLVisionPatchEmbed not in kinds
    ref = _original(policy.backbone)
    rng = np.random.default_rng(1)
    imgs = [
        {c: rng.integers(0, 255, (48, 48, 3), dtype=np.uint8) for c in policy.config.backbone.cameras} for _ in range(3)
    ]
    inputs = policy.prepare_inputs(imgs, ["put the red cube into the bowl"] * 3, ["Pick up the red cube", "", "x"])
    assert len(set(inputs["image_grid_thw"].prod(-1).tolist())) == 1  # equal images: the batched path
    outs = []
    for bb in (policy.backbone, ref):
        bb.zero_grad(set_to_none=True)
        f = bb(inputs).features
        (f * torch.linspace(-1, 1, f.numel()).view_as(f)).sum().backward()
        grads = {n: p.grad.clone() for n, p in bb.named_parameters() if p.grad is not None}
        outs.append((f.detach(), grads))
    (f_fast, g_fast), (f_ref, g_ref) = outs
    _close(f_fast, f_ref, "features")
    assert any("visual" in n and "qkv" in n for n in g_ref) and any("patch_embed" in n for n in g_ref)
    for name in g_ref:
        _close(g_fast[name], g_ref[name], name)
    assert policy.backbone.state_dict().keys() == ref.state_dict().keys()


def test_unequal_images_take_transformers_own_attention(policy):
    vis = policy.backbone.vlm.visual
    attn = next(m for m in vis.modules() if isinstance(m, vision_fast_paths.BatchedVisionAttention))
    ref = copy.deepcopy(attn)
    ref.__class__ = Qwen3VLVisionAttention
    dim, heads = attn.dim, attn.num_heads
    cu = torch.tensor([0, 4, 10], dtype=torch.int32)  # two images of 4 and 6 patches
    x = torch.randn(10, dim)
    angle = torch.randn(10, dim // heads)
    pe = (angle.cos(), angle.sin())
    torch.testing.assert_close(attn(x, cu, pe), ref(x, cu, pe))
    cu_eq = torch.tensor([0, 5, 10], dtype=torch.int32)
    torch.testing.assert_close(attn(x, cu_eq, pe), ref(x, cu_eq, pe), rtol=1e-5, atol=1e-6)


def test_a_backbone_with_fast_paths_copies_with_its_classes(policy):
    # GRPO keeps a frozen copy of the policy (copy.deepcopy): the swapped classes go with it
    again = copy.deepcopy(policy.backbone)
    assert {type(m) for m in again.modules()} >= {vision_fast_paths.BatchedVisionAttention}
    for a, b in zip(again.state_dict().values(), policy.backbone.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
