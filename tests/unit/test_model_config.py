"""Policy configs: the 4B backbone at its real size (meta device), the registry, serialisation."""

from __future__ import annotations

import pytest
import torch

from atomvla_core.model.config import (
    QWEN3VL_4B_PARAMETERS,
    PolicyConfig,
    get_policy_config,
    qwen3vl_4b_vlm_config,
)


def test_qwen3vl_4b_builds_on_meta_with_the_published_parameter_count():
    from atomvla_core.model.info import meta_policy, parameter_table

    policy = meta_policy(get_policy_config("qwen3vl-4b"))
    assert all(p.device.type == "meta" for p in policy.parameters())
    backbone = sum(p.numel() for p in policy.backbone.parameters())
    head = sum(p.numel() for p in policy.head.parameters())
    table = {r.name: r.parameters for r in parameter_table(policy)}
    print(f"qwen3vl-4b: backbone {backbone:,} + head {head:,} = {backbone + head:,} parameters")
    assert backbone == QWEN3VL_4B_PARAMETERS == 4_437_815_808
    assert table["backbone.visual"] + table["backbone.language_model"] == backbone
    assert table["head"] == head and table["total"] == backbone + head
    # 12 DiT blocks x 1024 wide: about 25 * width^2 each, plus embeddings.
    assert 12 * 25 * 1024**2 < head < 12 * 26 * 1024**2 + 10_000_000


def test_the_transformers_class_counts_agree():
    """Qwen3VLForConditionalGeneration ties lm_head to the embeddings, so it counts the same as Qwen3VLModel."""
    from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration

    with torch.device("meta"):
        full = Qwen3VLForConditionalGeneration(Qwen3VLConfig(**qwen3vl_4b_vlm_config()))
    assert full.lm_head.weight is full.model.language_model.embed_tokens.weight
    assert sum(p.numel() for p in full.parameters()) == QWEN3VL_4B_PARAMETERS


def test_registry_returns_independent_copies():
    a = get_policy_config("tiny")
    a.backbone.vlm_config["text_config"]["hidden_size"] = 1
    assert get_policy_config("tiny").backbone.hidden_size == 64
    with pytest.raises(ValueError, match="unknown policy config 'nope'; known: demo, libero, qwen3vl-4b, tiny"):
        get_policy_config("nope")


def test_dict_round_trip_and_dotted_replace():
    cfg = get_policy_config("tiny").replace(**{"backbone.input_mode": "instruction", "head.chunk_size": 4})
    again = PolicyConfig.from_dict(cfg.to_dict())
    assert again == cfg and again.backbone.vlm_config == cfg.backbone.vlm_config
    assert again.backbone.input_mode == "instruction" and again.head.chunk_size == 4


@pytest.mark.parametrize(
    "change, message",
    [
        ({"backbone.input_mode": "images"}, "input_mode must be one of"),
        ({"backbone.image_size": (60, 64)}, "multiples of patch"),
        ({"backbone.feature_layer": 3}, "feature_layer must be in 1..2"),
        ({"head.num_heads": 5}, "divisible by num_heads"),
    ],
)
def test_bad_configs_are_rejected_with_the_reason(change, message):
    with pytest.raises(ValueError, match=message):
        get_policy_config("tiny").replace(**change)


def test_demo_config_matches_the_experiment_driver_settings():
    # The demo checkpoint's config must equal what the runs that chose it trained: head view at
    # 96x160 (16:9 kept), 64-wide vision tower without patch merge, 128x3 DiT head, chunk 10.
    c = get_policy_config("demo")
    assert c.backbone.cameras == ("head",) and c.backbone.image_size == (96, 160)
    assert c.backbone.vlm_config["vision_config"]["hidden_size"] == 64
    assert (c.head.width, c.head.depth, c.head.chunk_size, c.head.context_positions) == (128, 3, 10, 256)
    assert c.head.context_positions >= 5 + c.backbone.tokens_per_image  # every image token has a position
    assert c.backbone.tokens_per_image == 240
    # the registry hands out copies: editing one never changes the next
    c.backbone.vlm_config["vision_config"]["hidden_size"] = 1
    assert get_policy_config("demo").backbone.vlm_config["vision_config"]["hidden_size"] == 64
