"""What the Qwen3-VL backbone sees: prompts per input mode, placeholders, features, real-weights loading."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from atomvla_core.model.config import get_policy_config
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.model.prompt import build_prompt, task_text

INSTR, SUB = "put the red cube into the bowl", "Pick up the red cube"


def _images(seed: int = 0, hw=(48, 80)):
    rng = np.random.default_rng(seed)
    return {c: rng.integers(0, 255, (*hw, 3), dtype=np.uint8) for c in ("head", "wrist_left", "wrist_right")}


@pytest.fixture(scope="module")
def policies():
    out = {}
    for mode in ("image_only", "instruction", "instruction_subtask"):
        torch.manual_seed(0)  # the same weights in every mode: only the input differs
        out[mode] = AtomVLAPolicy.build(get_policy_config("tiny").replace(**{"backbone.input_mode": mode})).eval()
    return out


def test_task_text_per_mode():
    assert task_text(INSTR, SUB, "image_only") == ""
    assert task_text(INSTR, SUB, "instruction") == f"Task: {INSTR}"
    assert task_text(INSTR, SUB, "instruction_subtask") == f"Task: {INSTR}\nSubtask: {SUB}"
    assert task_text(INSTR, "", "instruction_subtask") == f"Task: {INSTR}"  # unannotated frame
    p = build_prompt(["head", "wrist_left"], 2, INSTR, SUB, "instruction")
    assert p == (
        "<|im_start|>user\nhead: <|vision_start|><|image_pad|><|image_pad|><|vision_end|>\n"
        "wrist_left: <|vision_start|><|image_pad|><|image_pad|><|vision_end|>\n"
        f"Task: {INSTR}<|im_end|>\n<|im_start|>assistant\n"
    )


def test_the_three_input_modes_feed_different_token_ids(policies):
    ids = {}
    for mode, p in policies.items():
        inputs = p.processor([_images()], [INSTR], [SUB])
        ids[mode] = inputs["input_ids"][0].tolist()
        tok = p.processor.tokenizer
        text = tok.decode(ids[mode])
        assert ("Task: " + INSTR in text) == (mode != "image_only")
        assert ("Subtask: " + SUB in text) == (mode == "instruction_subtask")
        # image placeholders: 3 cameras x 16 tokens, each block labelled by its camera, in config order
        n_pad = ids[mode].count(p.processor.token_ids["<|image_pad|>"])
        assert n_pad == 3 * p.config.backbone.tokens_per_image == 48
        assert text.index("head:") < text.index("wrist_left:") < text.index("wrist_right:")
        assert torch.equal(
            inputs["mm_token_type_ids"][0].bool(), inputs["input_ids"][0] == p.processor.token_ids["<|image_pad|>"]
        )
        assert inputs["pixel_values"].shape == (3 * 64, 3 * 2 * 8 * 8)  # 3 images x 8x8 patches, resized to 64x64
    image_only, instr, full = ids["image_only"], ids["instruction"], ids["instruction_subtask"]
    assert len(image_only) < len(instr) < len(full)
    end = instr.index(policies["instruction"].processor.tokenizer.convert_tokens_to_ids("<|im_end|>"))
    assert full[:end] == instr[:end] and full[end] != instr[end]  # the subtask line follows the task line
    assert instr[: image_only.index(instr[end])] == image_only[: image_only.index(instr[end])]  # same image blocks


def test_features_follow_the_text_only_where_the_mode_shows_it(policies):
    """Changing the subtask changes H_t in instruction_subtask mode only; changing the instruction
    changes it in both text modes; image-only sees neither."""

    def feats(p, instr, sub):
        with torch.no_grad():
            ctx = p.encode_observations([_images()], np.zeros((1, 14)), [instr], [sub])
        return ctx.features[0][ctx.mask[0]]

    other_sub, other_instr = "Place the red cube into the bowl", "put the blue cube into the bowl"
    for mode, p in policies.items():
        base = feats(p, INSTR, SUB)
        sub_changed = feats(p, INSTR, other_sub)
        instr_changed = feats(p, other_instr, SUB)
        same_len = sub_changed.shape == base.shape
        assert (same_len and torch.equal(sub_changed, base)) == (mode != "instruction_subtask"), mode
        assert (instr_changed.shape == base.shape and torch.equal(instr_changed, base)) == (mode == "image_only"), mode
    # and the images always matter
    p = policies["image_only"]
    with torch.no_grad():
        a = p.encode_observations([_images(0)], np.zeros((1, 14)), [INSTR], [SUB]).features
        b = p.encode_observations([_images(1)], np.zeros((1, 14)), [INSTR], [SUB]).features
    assert not torch.allclose(a, b)


def test_batch_padding_is_masked(policies):
    p = policies["instruction_subtask"]
    inputs = p.processor([_images(), _images()], [INSTR, INSTR + " and then wave"], [SUB, SUB])
    lengths = inputs["attention_mask"].sum(1)
    assert lengths[0] < lengths[1] == inputs["input_ids"].shape[1]
    with torch.no_grad():
        out = p.backbone(inputs)
    assert out.mask.dtype == torch.bool and out.mask.sum(1).tolist() == lengths.tolist()
    with torch.no_grad():  # the shorter prompt alone gives the same features as inside the padded batch
        alone = p.backbone(p.processor([_images()], [INSTR], [SUB]))
    torch.testing.assert_close(out.features[0, : lengths[0]], alone.features[0], atol=1e-5, rtol=1e-4)


def test_feature_layer_cuts_the_language_model():
    cfg = get_policy_config("tiny").replace(**{"backbone.feature_layer": 1})
    p = AtomVLAPolicy.build(cfg)
    assert len(p.backbone.vlm.language_model.layers) == 1


def test_missing_camera_and_bad_image_are_explained(policies):
    p = policies["instruction"]
    imgs = _images()
    del imgs["wrist_right"]
    with pytest.raises(ValueError, match=r"missing camera images \['wrist_right'\]"):
        p.processor([imgs], [INSTR], [SUB])
    imgs = _images()
    imgs["head"] = imgs["head"].astype(np.float32)
    with pytest.raises(ValueError, match="camera 'head': expected an \\(H, W, 3\\) uint8"):
        p.processor([imgs], [INSTR], [SUB])
    with pytest.raises(ValueError, match="image placeholders"):
        p.processor([_images()], ["look at <|image_pad|>"], [SUB])


def test_real_weights_load_from_a_local_directory(tmp_path):
    """The path a user with Qwen3-VL weights on disk takes, exercised with a tiny model saved the way
    transformers saves Qwen3VLForConditionalGeneration (safetensors, tokenizer, preprocessor)."""
    from transformers import Qwen3VLForConditionalGeneration

    from atomvla_core.model.backbone import hf_vlm_config
    from atomvla_core.model.processor import build_tiny_tokenizer, default_preprocessor

    base = get_policy_config("tiny")
    tok = build_tiny_tokenizer()
    ids = {"image_token_id": 12, "vision_start_token_id": 9, "vision_end_token_id": 10}
    torch.manual_seed(3)
    hf = Qwen3VLForConditionalGeneration(hf_vlm_config(base.backbone, ids))
    hf.save_pretrained(tmp_path)
    tok.save_pretrained(tmp_path)
    (tmp_path / "preprocessor_config.json").write_text(
        json.dumps({"image_processor_type": "Qwen2VLImageProcessorFast", **default_preprocessor(base.backbone)})
    )
    assert not list(tmp_path.glob("*.bin")) and list(tmp_path.glob("*.safetensors"))

    policy = AtomVLAPolicy.build(base.replace(**{"backbone.weights_dir": str(tmp_path)}))
    want = hf.model.state_dict()
    got = policy.backbone.vlm.state_dict()
    assert set(got) == set(want)
    for k in want:
        torch.testing.assert_close(got[k], want[k], rtol=0, atol=0, msg=k)
    assert policy.processor.special_token_ids == ids
