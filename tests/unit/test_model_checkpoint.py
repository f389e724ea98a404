"""Checkpoints: self-contained, round-trip identical, pickle refused."""

from __future__ import annotations

import json
import pickle
import zipfile

import numpy as np
import pytest
import torch

from atomvla_core.model.checkpoint import CheckpointError, PickleRefusedError, load_policy, save_policy
from atomvla_core.model.config import get_policy_config
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.robot.spec import home_position

INSTR, SUB = "put the red cube into the bowl", "Pick up the red cube"


def _images(seed: int = 0):
    rng = np.random.default_rng(seed)
    return {c: rng.integers(0, 255, (72, 96, 3), dtype=np.uint8) for c in ("head", "wrist_left", "wrist_right")}


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    torch.manual_seed(0)
    p = AtomVLAPolicy.build(get_policy_config("tiny").replace(**{"backbone.input_mode": "instruction"}))
    for prm in p.head.parameters():
        torch.nn.init.normal_(prm, std=0.05)
    rng = np.random.default_rng(0)
    data = home_position() + rng.normal(scale=0.3, size=(30, 14))
    p.normalizer = Normalizer.fit(data, data, "quantile")
    path = save_policy(p.eval(), tmp_path_factory.mktemp("ckpt") / "policy")
    return p, path


def test_layout_is_self_contained(saved):
    _, path = saved
    names = sorted(str(f.relative_to(path)) for f in path.rglob("*") if f.is_file())
    assert names == [
        "config.json",
        "model.safetensors",
        "normalization.json",
        "preprocessor_config.json",
        "tokenizer/tokenizer.json",
        "tokenizer/tokenizer_config.json",
    ]
    meta = json.loads((path / "config.json").read_text())
    assert meta["format"] == "atomvla-policy" and meta["policy"]["name"] == "tiny"
    assert meta["policy"]["backbone"]["input_mode"] == "instruction"


def test_round_trip_gives_identical_outputs(saved):
    p, path = saved
    q = load_policy(path)
    assert q.config == p.config and q.normalizer.kind == "quantile"
    sp, sq = p.state_dict(), q.state_dict()
    assert set(sp) == set(sq) and all(torch.equal(sp[k], sq[k]) for k in sp)
    for seed in (0, 1):
        a = p.predict_chunk(_images(seed), home_position(), INSTR, SUB, seed=seed)
        b = q.predict_chunk(_images(seed), home_position(), INSTR, SUB, seed=seed)
        np.testing.assert_array_equal(a, b)
    assert p.processor.prompt(INSTR, SUB) == q.processor.prompt(INSTR, SUB)
    ids_p = p.processor([_images()], [INSTR], [SUB])["input_ids"]
    assert torch.equal(ids_p, q.processor([_images()], [INSTR], [SUB])["input_ids"])


def test_saving_again_replaces_the_directory(saved, tmp_path):
    p, _ = saved
    path = tmp_path / "ck"
    save_policy(p, path)
    (path / "stray.txt").write_text("old")
    save_policy(p, path)
    assert not (path / "stray.txt").exists() and (path / "model.safetensors").is_file()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]  # no temporary leftovers


def test_saving_never_replaces_a_directory_that_is_not_a_checkpoint(saved, tmp_path):
    p, _ = saved
    (tmp_path / "notes.txt").write_text("precious")
    with pytest.raises(CheckpointError, match="refusing to replace .* not an AtomVLA policy checkpoint"):
        save_policy(p, tmp_path)
    assert (tmp_path / "notes.txt").read_text() == "precious"


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("how", ["pt_file", "renamed_safetensors", "magic_in_json", "torch_zip"])
def test_pickle_is_refused(saved, tmp_path, how):
    _, path = saved
    ck = _copy(path, tmp_path / "ck")
    payload = pickle.dumps({"weights": [1, 2, 3]}, protocol=4)  # never loaded, only written
    if how == "pt_file":
        (ck / "extra_weights.pt").write_bytes(payload)
        bad = "extra_weights.pt"
    elif how == "renamed_safetensors":
        (ck / "model.safetensors").write_bytes(payload)
        bad = "model.safetensors"
    elif how == "magic_in_json":
        (ck / "normalization.json").write_bytes(payload)
        bad = "normalization.json"
    else:
        with zipfile.ZipFile(ck / "weights.zip", "w") as z:
            z.writestr("archive/data.pkl", payload)
        bad = "weights.zip"
    with pytest.raises(PickleRefusedError, match=f"refusing checkpoint .*{bad}.*arbitrary code"):
        load_policy(ck)


def test_not_a_checkpoint_is_explained(tmp_path):
    with pytest.raises(CheckpointError, match="not a directory"):
        load_policy(tmp_path / "missing")
    with pytest.raises(CheckpointError, match="no config.json"):
        load_policy(tmp_path)


def test_mismatched_weights_are_reported(saved, tmp_path):
    _, path = saved
    ck = _copy(path, tmp_path / "ck")
    meta = json.loads((ck / "config.json").read_text())
    meta["policy"]["head"]["depth"] = 3
    (ck / "config.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="weights do not match the config"):
        load_policy(ck)


def test_backbone_can_stay_in_the_weights_directory(saved, tmp_path):
    """A frozen pretrained backbone need not be copied into every checkpoint."""
    from transformers import Qwen3VLForConditionalGeneration

    p, _ = saved
    wd = tmp_path / "qwen"
    full = Qwen3VLForConditionalGeneration(p.backbone.hf_config)
    full.model.load_state_dict(p.backbone.vlm.state_dict())
    full.save_pretrained(wd)
    p.processor.tokenizer.save_pretrained(wd)
    (wd / "preprocessor_config.json").write_text(json.dumps(p.processor.preprocessor))
    cfg = p.config.replace(**{"backbone.weights_dir": str(wd), "backbone.trainable": False})
    frozen = AtomVLAPolicy.build(cfg, normalizer=p.normalizer)
    frozen.head.load_state_dict(p.head.state_dict())
    ck = save_policy(frozen.eval(), tmp_path / "head_only", include_backbone=False)
    from safetensors import safe_open

    with safe_open(str(ck / "model.safetensors"), "pt") as f:
        assert all(k.startswith("head.") for k in f.keys())
    q = load_policy(ck)
    np.testing.assert_array_equal(
        q.predict_chunk(_images(), home_position(), INSTR, SUB, seed=0),
        p.predict_chunk(_images(), home_position(), INSTR, SUB, seed=0),
    )
    with pytest.raises(CheckpointError, match="saved without its backbone"):
        load_policy(ck, weights_dir=tmp_path / "nowhere")
