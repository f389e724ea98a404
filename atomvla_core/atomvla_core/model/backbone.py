"""The Qwen3-VL backbone: H_t = f_VLM(O_t, I_t + SI_t), the token features the action head reads.

transformers' Qwen3VLModel (vision tower + DeepStack + M-RoPE language model, no LM head) is used
as is. Real weights load from a local directory only (`Qwen3VLForConditionalGeneration.
from_pretrained(dir, local_files_only=True, use_safetensors=True)`, whose `.model` we keep; its
lm_head is tied to the input embeddings, so dropping it loses no parameter).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from atomvla_core.model.config import BackboneConfig

MODEL_INPUT_KEYS = ("input_ids", "attention_mask", "mm_token_type_ids", "pixel_values", "image_grid_thw")


@dataclass
class BackboneOutput:
    features: torch.Tensor  # (B, L, D) H_t
    mask: torch.Tensor  # (B, L) bool, True where a real (non-padding) token is


def hf_vlm_config(config: BackboneConfig, special_token_ids: Mapping[str, int]):
    """transformers.Qwen3VLConfig for this backbone: placeholder ids from the tokenizer, layers cut at feature_layer."""
    from transformers import Qwen3VLConfig

    d: dict[str, Any] = copy.deepcopy(config.vlm_config)
    d.update(special_token_ids)
    if config.feature_layer is not None:
        d["text_config"]["num_hidden_layers"] = config.feature_layer
    cfg = Qwen3VLConfig(**d)
    cfg._attn_implementation = "sdpa"
    cfg.text_config._attn_implementation = "sdpa"
    cfg.vision_config._attn_implementation = "sdpa"
    return cfg


def read_weights_vlm_config(weights_dir: str | Path) -> dict[str, Any]:
    """The config.json of a local Qwen3-VL weights directory, checked to be Qwen3-VL."""
    path = Path(weights_dir) / "config.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"{weights_dir}: no config.json; expected a local Qwen3-VL weights directory "
            "(e.g. a download of Qwen/Qwen3-VL-4B-Instruct)"
        )
    d = json.loads(path.read_text())
    if d.get("model_type") != "qwen3_vl":
        raise ValueError(f"{path}: model_type {d.get('model_type')!r}, expected 'qwen3_vl'")
    return d


class QwenVLBackbone(nn.Module):
    def __init__(
        self, config: BackboneConfig, special_token_ids: Mapping[str, int], vlm: nn.Module | None = None
    ) -> None:
        super().__init__()
        from transformers import Qwen3VLModel

        self.config = config
        self.hf_config = hf_vlm_config(config, special_token_ids)
        self.vlm = vlm if vlm is not None else Qwen3VLModel(self.hf_config)
        from atomvla_core.model import vision_fast_paths

        vision_fast_paths.install(self.vlm)
        if not config.trainable:
            self.vlm.requires_grad_(False)

    @classmethod
    def from_pretrained(
        cls, config: BackboneConfig, special_token_ids: Mapping[str, int], dtype: torch.dtype | None = None
    ) -> "QwenVLBackbone":
        from transformers import Qwen3VLForConditionalGeneration

        if config.weights_dir is None:
            raise ValueError("from_pretrained needs backbone.weights_dir (a local Qwen3-VL directory)")
        hf_cfg = hf_vlm_config(config, special_token_ids)
        for key, want in special_token_ids.items():
            got = config.vlm_config.get(key)
            if got is not None and got != want:
                raise ValueError(
                    f"{config.weights_dir}: tokenizer has {key}={want}, the model config {got}; "
                    "tokenizer.json and config.json come from different models"
                )
        full = Qwen3VLForConditionalGeneration.from_pretrained(
            config.weights_dir,
            config=hf_cfg,
            local_files_only=True,
            use_safetensors=True,
            dtype=dtype or torch.float32,
        )
        return cls(config, special_token_ids, vlm=full.model)

    @property
    def hidden_size(self) -> int:
        return self.config.hidden_size

    def train(self, mode: bool = True) -> "QwenVLBackbone":
        super().train(mode)
        if not self.config.trainable:
            self.vlm.eval()  # a frozen backbone is a fixed function
        return self

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> BackboneOutput:
        kwargs = {k: inputs[k] for k in MODEL_INPUT_KEYS}
        with torch.set_grad_enabled(self.config.trainable and torch.is_grad_enabled()):
            out = self.vlm(**kwargs, use_cache=False)
        return BackboneOutput(features=out.last_hidden_state, mask=kwargs["attention_mask"].bool())
