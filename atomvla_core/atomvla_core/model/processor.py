"""Observations -> Qwen3-VL inputs, without torchvision and without the hub.

The stock Qwen3VLProcessor needs torchvision (for video), so this is an image-only equivalent:
transformers' Qwen2VLImageProcessorPil (rescale, normalise, patchify; the same maths Qwen3-VL's
preprocessor uses) plus a tokenizer, and the prompt of `prompt.py` with each image's placeholder
expanded to its token count. The tokenizer comes from the weights directory for real weights;
otherwise a tiny byte-level BPE is trained offline on an in-repo corpus with the Qwen special
tokens at ids 0..13.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from atomvla_core.model.config import ASSETS, QWEN_SPECIAL_TOKENS, TINY_VOCAB_SIZE, BackboneConfig
from atomvla_core.model.image_resize import resize_to_model
from atomvla_core.model.prompt import IMAGE_PAD, PAD, VISION_END, VISION_START, build_prompt

TOKENIZER_DIR = "tokenizer"
PREPROCESSOR_FILE = "preprocessor_config.json"
TINY_CORPUS_PATH = ASSETS / "tiny_tokenizer_corpus.txt"
# The preprocessor fields that change the pixels; everything else (resizing) is ours.
_PREPROCESSOR_KEYS = ("image_mean", "image_std", "rescale_factor", "patch_size", "merge_size", "temporal_patch_size")


@lru_cache(maxsize=1)
def _tiny_tokenizer_json() -> str:
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers

    lines = [ln for ln in TINY_CORPUS_PATH.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=TINY_VOCAB_SIZE,
        special_tokens=list(QWEN_SPECIAL_TOKENS),
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(lines, trainer)
    return tok.to_str()


def build_tiny_tokenizer():
    """The offline tokenizer for configs without weights (deterministic: trained on the corpus file)."""
    from tokenizers import Tokenizer
    from transformers import PreTrainedTokenizerFast

    tok = PreTrainedTokenizerFast(
        tokenizer_object=Tokenizer.from_str(_tiny_tokenizer_json()),
        eos_token="<|im_end|>",
        pad_token=PAD,
        padding_side="right",
    )
    ids = [tok.convert_tokens_to_ids(t) for t in QWEN_SPECIAL_TOKENS]
    assert ids == list(range(len(QWEN_SPECIAL_TOKENS))), ids
    return tok


def load_tokenizer(path: str | Path):
    """A tokenizer saved by transformers (tokenizer.json ...) in a local directory; never the hub."""
    from transformers import AutoTokenizer

    path = Path(path)
    if not (path / "tokenizer.json").is_file():
        raise FileNotFoundError(
            f"{path}: no tokenizer.json (expected a local Qwen3-VL weights or checkpoint directory)"
        )
    tok = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
    tok.padding_side = "right"
    if tok.pad_token is None:
        tok.pad_token = PAD
    return tok


def default_preprocessor(config: BackboneConfig) -> dict[str, Any]:
    """Qwen3-VL's pixel maths (mean = std = 0.5) at the config's patch geometry."""
    v = config.vlm_config["vision_config"]
    return {
        "image_mean": [0.5, 0.5, 0.5],
        "image_std": [0.5, 0.5, 0.5],
        "rescale_factor": 1 / 255,
        "patch_size": int(v["patch_size"]),
        "merge_size": int(v["spatial_merge_size"]),
        "temporal_patch_size": int(v["temporal_patch_size"]),
    }


def read_preprocessor(path: str | Path) -> dict[str, Any]:
    with open(path) as f:
        d = json.load(f)
    return {k: d[k] for k in _PREPROCESSOR_KEYS if k in d}


class PolicyProcessor:
    """Batches of (camera images, instruction, subtask) -> the tensors Qwen3VLModel.forward takes."""

    def __init__(self, config: BackboneConfig, tokenizer, preprocessor: Mapping[str, Any]) -> None:
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

        self.config = config
        self.tokenizer = tokenizer
        self.preprocessor = dict(preprocessor)
        v = config.vlm_config["vision_config"]
        for key, want in (
            ("patch_size", v["patch_size"]),
            ("merge_size", v["spatial_merge_size"]),
            ("temporal_patch_size", v["temporal_patch_size"]),
        ):
            if int(self.preprocessor.get(key, want)) != int(want):
                raise ValueError(
                    f"preprocessor {key}={self.preprocessor[key]} disagrees with the vision config ({want})"
                )
        self.image_processor = Qwen2VLImageProcessorPil(do_resize=False, **self.preprocessor)
        self.token_ids = {t: tokenizer.convert_tokens_to_ids(t) for t in (IMAGE_PAD, VISION_START, VISION_END, PAD)}
        unknown = [t for t, i in self.token_ids.items() if i is None or i == tokenizer.unk_token_id]
        if unknown:
            raise ValueError(f"tokenizer lacks the Qwen special tokens {unknown}")

    # -- construction / persistence
    @classmethod
    def for_config(cls, config: BackboneConfig) -> "PolicyProcessor":
        if config.weights_dir is None:
            return cls(config, build_tiny_tokenizer(), default_preprocessor(config))
        wd = Path(config.weights_dir)
        pre = (
            read_preprocessor(wd / PREPROCESSOR_FILE)
            if (wd / PREPROCESSOR_FILE).is_file()
            else default_preprocessor(config)
        )
        return cls(config, load_tokenizer(wd), pre)

    def save(self, directory: str | Path) -> None:
        directory = Path(directory)
        self.tokenizer.save_pretrained(str(directory / TOKENIZER_DIR))
        (directory / PREPROCESSOR_FILE).write_text(json.dumps(self.preprocessor, indent=1) + "\n")

    @classmethod
    def load(cls, config: BackboneConfig, directory: str | Path) -> "PolicyProcessor":
        directory = Path(directory)
        return cls(config, load_tokenizer(directory / TOKENIZER_DIR), read_preprocessor(directory / PREPROCESSOR_FILE))

    # -- processing
    @property
    def special_token_ids(self) -> dict[str, int]:
        """The ids the VLM config must use for the placeholders of this tokenizer."""
        return {
            "image_token_id": self.token_ids[IMAGE_PAD],
            "vision_start_token_id": self.token_ids[VISION_START],
            "vision_end_token_id": self.token_ids[VISION_END],
        }

    def prompt(self, instruction: str, subtask: str) -> str:
        c = self.config
        return build_prompt(c.cameras, c.tokens_per_image, instruction, subtask, c.input_mode)

    def resize(self, image: np.ndarray, camera: str) -> np.ndarray:
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(
                f"camera {camera!r}: expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}"
            )
        h, w = self.config.image_size
        if image.shape[:2] == (h, w):
            return image
        return resize_to_model(image, w, h)

    def __call__(
        self,
        images: Sequence[Mapping[str, np.ndarray]],
        instructions: Sequence[str],
        subtasks: Sequence[str],
    ) -> dict[str, torch.Tensor]:
        if not (len(images) == len(instructions) == len(subtasks)) or not images:
            raise ValueError(
                f"batch sizes disagree: {len(images)} image sets, {len(instructions)} instructions, {len(subtasks)} subtasks"
            )
        flat = []
        for sample in images:
            missing = [c for c in self.config.cameras if c not in sample]
            if missing:
                raise ValueError(
                    f"missing camera images {missing}; the policy expects {list(self.config.cameras)}, got {sorted(sample)}"
                )
            flat.extend(self.resize(sample[c], c) for c in self.config.cameras)
        pix = self.image_processor(images=flat, return_tensors="pt")
        texts = [self.prompt(i, s) for i, s in zip(instructions, subtasks, strict=True)]
        enc = self.tokenizer(texts, padding=True, return_tensors="pt", add_special_tokens=False)
        input_ids = enc["input_ids"]
        n_img = int((input_ids == self.token_ids[IMAGE_PAD]).sum())
        expect = len(flat) * self.config.tokens_per_image
        if n_img != expect:  # e.g. an instruction that itself contains "<|image_pad|>"
            raise ValueError(
                f"prompt holds {n_img} image placeholders, expected {expect}; remove special tokens from the text"
            )
        mm = (input_ids == self.token_ids[IMAGE_PAD]).to(torch.int32)
        return {
            "input_ids": input_ids,
            "attention_mask": enc["attention_mask"],
            "mm_token_type_ids": mm,
            "pixel_values": pix["pixel_values"],
            "image_grid_thw": pix["image_grid_thw"],
        }
