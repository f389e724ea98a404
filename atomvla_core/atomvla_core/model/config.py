"""Policy configurations: frozen dataclasses and a named registry ("tiny", "demo", "qwen3vl-4b").

A PolicyConfig is everything needed to rebuild the network (it is written to a checkpoint's
config.json); where the pretrained Qwen3-VL weights live is a run-time choice (`weights_dir`),
recorded too so a checkpoint that left the frozen backbone out can find it again.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Literal

from atomvla_core.data.episode import CAMERA_NAMES
from atomvla_core.robot.embodiment import LIBERO_PANDA, R1_LITE, Embodiment, get_embodiment
from atomvla_core.robot.spec import ACTION_DIM

InputMode = Literal["image_only", "instruction", "instruction_subtask"]
INPUT_MODES: tuple[str, ...] = ("image_only", "instruction", "instruction_subtask")
NormalizationKind = Literal["mean_std", "quantile"]

ASSETS = Path(__file__).parent / "assets"
QWEN3VL_4B_CONFIG_PATH = ASSETS / "qwen3vl_4b_instruct_config.json"
# Qwen3-VL-4B-Instruct as the paper uses it; counted on Qwen3VLModel (= Qwen3VLForConditionalGeneration,
# whose lm_head is tied to the input embeddings and so adds no parameters).
QWEN3VL_4B_PARAMETERS = 4_437_815_808


@dataclass(frozen=True)
class BackboneConfig:
    """The Qwen3-VL feature extractor f_VLM(O_t, I_t + SI_t) -> H_t."""

    vlm_config: dict[str, Any] = field(hash=False, repr=False)  # kwargs of transformers.Qwen3VLConfig
    image_size: tuple[int, int] = (224, 224)  # (H, W) every camera is resized to; multiple of patch*merge
    cameras: tuple[str, ...] = CAMERA_NAMES
    input_mode: InputMode = "instruction_subtask"
    # H_t = output of this many decoder layers (then the model's final RMSNorm); None = all layers.
    # Layers past it are not built, so they cost neither memory nor time.
    feature_layer: int | None = None
    trainable: bool = True  # SFT trains backbone and head jointly (method.md); False freezes it
    # Local Qwen3-VL directory (safetensors, tokenizer.json, preprocessor_config.json). None: random
    # init and the tiny offline tokenizer (tests, meta-device counts, random-weight benchmarks).
    weights_dir: str | None = None

    def __post_init__(self) -> None:
        if self.input_mode not in INPUT_MODES:
            raise ValueError(f"input_mode must be one of {INPUT_MODES}, got {self.input_mode!r}")
        if not self.cameras:
            raise ValueError("cameras must name at least one camera")
        factor = self.patch_size * int(self.vlm_config["vision_config"]["spatial_merge_size"])
        h, w = self.image_size
        if h % factor or w % factor or h <= 0 or w <= 0:
            raise ValueError(f"image_size {self.image_size} must be positive multiples of patch*merge = {factor}")
        n_layers = int(self.vlm_config["text_config"]["num_hidden_layers"])
        if self.feature_layer is not None and not 1 <= self.feature_layer <= n_layers:
            raise ValueError(f"feature_layer must be in 1..{n_layers} or None, got {self.feature_layer}")

    @property
    def patch_size(self) -> int:
        return int(self.vlm_config["vision_config"]["patch_size"])

    @property
    def hidden_size(self) -> int:
        return int(self.vlm_config["text_config"]["hidden_size"])

    @property
    def tokens_per_image(self) -> int:
        merge = int(self.vlm_config["vision_config"]["spatial_merge_size"])
        h, w = self.image_size
        return (h // self.patch_size) * (w // self.patch_size) // (merge * merge)


@dataclass(frozen=True)
class ActionHeadConfig:
    """The DiT action expert A_phi(x_tau, tau; H_t, s_t)."""

    width: int = 1024
    depth: int = 12
    num_heads: int = 16
    mlp_ratio: float = 4.0
    chunk_size: int = 10  # N, the action horizon (R1 Lite setting of the paper)
    action_dim: int = ACTION_DIM
    state_dim: int = ACTION_DIM
    time_embed_dim: int = 256  # sinusoidal features of tau before the MLP
    # Learned embeddings added to the first `context_positions` context tokens (0: none). The
    # prompt puts the images first, so token i is always the same image patch: the head can tell
    # *where* a token is, which the backbone's features carry only weakly in a small model trained
    # from scratch (M-RoPE shapes attention scores, not the values the head reads).
    context_positions: int = 0
    # Dimensions of an object-position estimate added to the head's conditioning c (next to tau and
    # s_t; 0: none). The policy feeds its object probe's readout (model/object_probe.py), so
    # where the bowl is reaches every block's modulation directly instead of through attention.
    object_inputs: int = 0

    def __post_init__(self) -> None:
        if self.object_inputs < 0:
            raise ValueError(f"object_inputs must be >= 0, got {self.object_inputs}")
        if self.width % self.num_heads:
            raise ValueError(f"width {self.width} must be divisible by num_heads {self.num_heads}")
        if self.chunk_size < 1 or self.action_dim < 1 or self.depth < 1:
            raise ValueError("chunk_size, action_dim and depth must be >= 1")
        if self.context_positions < 0:
            raise ValueError(f"context_positions must be >= 0, got {self.context_positions}")


@dataclass(frozen=True)
class FlowConfig:
    num_steps: int = 10  # K Euler steps at inference
    # Std of the initial noise a^(0) at inference (predict_chunk): 1 samples the learned
    # distribution; < 1 draws chunks nearer its mode, so consecutive chunks of one observation
    # stream agree more (less jitter after blending). Training and GRPO always use N(0, I).
    noise_scale: float = 1.0
    # Chunks drawn per observation at inference (predict_chunk), averaged in normalised action
    # space: the mean of K samples of the learned distribution has 1/K of its variance, so the arm
    # goes where the samples agree rather than where one draw lands (each draw starts from N(0, I),
    # the noise the head was trained on; an all-zero a^(0) lies far outside it). 1: one sample.
    num_samples: int = 1

    def __post_init__(self) -> None:
        if self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {self.num_steps}")
        if not 0.0 <= self.noise_scale <= 1.0:
            raise ValueError(f"noise_scale must be in [0, 1], got {self.noise_scale}")


@dataclass(frozen=True)
class PolicyConfig:
    name: str
    backbone: BackboneConfig
    head: ActionHeadConfig = ActionHeadConfig()
    flow: FlowConfig = FlowConfig()
    normalization: NormalizationKind = "mean_std"
    # A readout of the task objects' table positions from the head's context
    # (model/object_probe.py), trained by SFT's --object-loss; inference runs it only when the head
    # is conditioned on it (head.object_inputs).
    object_probe: bool = False
    # What the head's chunk means: "absolute" joint targets, or "delta" (arm targets relative to
    # the state s_t the chunk was computed from; model/action_space.py).
    action_mode: str = "absolute"
    # What the state and action vectors hold (robot/embodiment.py): the R1 Lite's 14 joints, or
    # LIBERO's Panda (8-D EEF state, 7-D OSC_POSE actions).
    embodiment: str = R1_LITE.name

    @property
    def spec(self) -> Embodiment:
        return get_embodiment(self.embodiment)

    def __post_init__(self) -> None:
        e = get_embodiment(self.embodiment)
        if (self.head.state_dim, self.head.action_dim) != (e.state_dim, e.action_dim):
            raise ValueError(
                f"head.state_dim/action_dim {self.head.state_dim}/{self.head.action_dim} do not fit the embodiment "
                f"{e.name} ({e.state_dim}/{e.action_dim})"
            )
        if self.action_mode == "delta" and not e.relative:
            raise ValueError(f"action_mode delta: {e.name}'s actions have no dims relative to the state")
        if self.head.object_inputs and not self.object_probe:
            raise ValueError("head.object_inputs needs object_probe: the head is fed the probe's readout")
        if self.action_mode not in ("absolute", "delta"):
            raise ValueError(f"action_mode must be absolute or delta, got {self.action_mode!r}")

    def replace(self, **changes: Any) -> "PolicyConfig":
        """Copy with top-level fields or dotted sub-fields changed: replace(**{"backbone.trainable": False})."""
        top: dict[str, Any] = {}
        nested: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            if "." in key:
                part, sub = key.split(".", 1)
                nested.setdefault(part, {})[sub] = value
            else:
                top[key] = value
        for part, subs in nested.items():
            top[part] = dataclasses.replace(getattr(self, part), **subs)
        return dataclasses.replace(self, **top)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "PolicyConfig":
        try:
            b = dict(d["backbone"])
            b["image_size"] = tuple(b["image_size"])
            b["cameras"] = tuple(b["cameras"])
            return cls(
                name=d["name"],
                backbone=BackboneConfig(**b),
                head=ActionHeadConfig(**d.get("head", {})),
                flow=FlowConfig(**d.get("flow", {})),
                normalization=d.get("normalization", "mean_std"),
                object_probe=bool(d.get("object_probe", False)),
                action_mode=d.get("action_mode", "absolute"),
                embodiment=d.get("embodiment", R1_LITE.name),
            )
        except (KeyError, TypeError) as e:
            raise ValueError(f"not a valid policy config ({e}); was it written by another version?") from e


# ---- registry -----------------------------------------------------------------------------------

# Qwen special tokens in the order of the real vocabulary (151643..151656); the tiny tokenizer
# puts them first, at ids 0..13, and the tiny VLM config uses those ids.
QWEN_SPECIAL_TOKENS: tuple[str, ...] = (
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|object_ref_start|>",
    "<|object_ref_end|>",
    "<|box_start|>",
    "<|box_end|>",
    "<|quad_start|>",
    "<|quad_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|vision_pad|>",
    "<|image_pad|>",
    "<|video_pad|>",
)
TINY_VOCAB_SIZE = 512


def tiny_vlm_config() -> dict[str, Any]:
    """A Qwen3-VL with the real architecture at toy widths: 2 vision + 2 text layers, 64-wide."""
    ids = {t: i for i, t in enumerate(QWEN_SPECIAL_TOKENS)}
    return {
        "model_type": "qwen3_vl",
        "text_config": {
            "vocab_size": TINY_VOCAB_SIZE,
            "hidden_size": 64,
            "intermediate_size": 128,
            "num_hidden_layers": 2,
            "num_attention_heads": 4,
            "num_key_value_heads": 2,
            "head_dim": 16,
            "max_position_embeddings": 4096,
            "rms_norm_eps": 1e-6,
            "hidden_act": "silu",
            "rope_parameters": {
                "rope_type": "default",
                "rope_theta": 10000.0,
                "mrope_section": [4, 2, 2],
                "mrope_interleaved": True,
            },
            "tie_word_embeddings": True,
            "bos_token_id": ids["<|endoftext|>"],
            "eos_token_id": ids["<|im_end|>"],
        },
        "vision_config": {
            "depth": 2,
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_heads": 2,
            "patch_size": 8,
            "spatial_merge_size": 2,
            "temporal_patch_size": 2,
            "out_hidden_size": 64,
            "num_position_embeddings": 64,
            "deepstack_visual_indexes": [0],
            "hidden_act": "gelu_pytorch_tanh",
        },
        "image_token_id": ids["<|image_pad|>"],
        "video_token_id": ids["<|video_pad|>"],
        "vision_start_token_id": ids["<|vision_start|>"],
        "vision_end_token_id": ids["<|vision_end|>"],
        "tie_word_embeddings": True,
    }


@lru_cache(maxsize=1)
def _qwen3vl_4b_vlm_config() -> str:
    with open(QWEN3VL_4B_CONFIG_PATH) as f:
        return f.read()


def qwen3vl_4b_vlm_config() -> dict[str, Any]:
    return json.loads(_qwen3vl_4b_vlm_config())


def _tiny() -> PolicyConfig:
    return PolicyConfig(
        name="tiny",
        backbone=BackboneConfig(vlm_config=tiny_vlm_config(), image_size=(64, 64)),
        head=ActionHeadConfig(width=64, depth=2, num_heads=4, chunk_size=10, time_embed_dim=64),
        flow=FlowConfig(num_steps=10),
    )


def _demo() -> PolicyConfig:
    """The committed demo checkpoint's configuration (checkpoints/demo): the tiny Qwen3-VL with a
    64-wide vision tower, on the head camera only at 96x160 (16:9 kept, so the 4 cm cube spans ~5 px;
    at "tiny"'s 64x64 squash it was ~2 px and the policy never found it), and a 128-wide, 3-block
    DiT head with learned positions on its first 256 context tokens (the prompt's image tokens:
    the head can tell where the cube's token is). No 2x2 patch merge (spatial_merge_size 1): each
    of the 12x20 image tokens is one 8x8 patch, so the cube dominates its token instead of filling a
    tenth of a merged 16x16 one; with the merge the policy reached for the mean cube position
    whatever the layout (10-14 cm off). Costs ~1.5x the training time per step on 2 CPU cores.
    Head camera only: three 96x160 views cost 2x the training time, and the head view shows the
    cube, the bowl and the gripper over the whole task."""
    vlm = tiny_vlm_config()
    vlm["vision_config"].update(hidden_size=64, intermediate_size=128, spatial_merge_size=1)
    return PolicyConfig(
        name="demo",
        backbone=BackboneConfig(vlm_config=vlm, image_size=(96, 160), cameras=("head",)),
        head=ActionHeadConfig(width=128, depth=3, num_heads=4, chunk_size=10, time_embed_dim=64, context_positions=256),
        flow=FlowConfig(num_steps=10),
    )


def _libero() -> PolicyConfig:
    """LIBERO's Panda (robot/embodiment.py): the demo's tiny backbone on both LIBERO cameras at
    128x128 (the size `eval libero` then asks for), 16x16 patches without a merge (8x8 tokens a
    camera: a LIBERO object at 128 px spans about one patch), and the demo's head with learned
    positions on the 128 image tokens; chunks of 8 for the protocol's re-plan of 4."""
    vlm = tiny_vlm_config()
    vlm["vision_config"].update(hidden_size=64, intermediate_size=128, spatial_merge_size=1, patch_size=16)
    e = LIBERO_PANDA
    return PolicyConfig(
        name="libero",
        backbone=BackboneConfig(vlm_config=vlm, image_size=(128, 128), cameras=e.cameras),
        head=ActionHeadConfig(
            width=128,
            depth=3,
            num_heads=4,
            chunk_size=8,
            action_dim=e.action_dim,
            state_dim=e.state_dim,
            time_embed_dim=64,
            context_positions=128,
        ),
        flow=FlowConfig(num_steps=10),
        embodiment=e.name,
    )


def _qwen3vl_4b() -> PolicyConfig:
    return PolicyConfig(
        name="qwen3vl-4b",
        backbone=BackboneConfig(vlm_config=qwen3vl_4b_vlm_config(), image_size=(224, 224)),
        head=ActionHeadConfig(width=1024, depth=12, num_heads=16, chunk_size=10),
        flow=FlowConfig(num_steps=10),
    )


POLICY_CONFIGS: dict[str, Callable[[], PolicyConfig]] = {
    "tiny": _tiny,
    "demo": _demo,
    "libero": _libero,
    "qwen3vl-4b": _qwen3vl_4b,
}


def get_policy_config(name: str) -> PolicyConfig:
    """A fresh copy of a registered configuration (the registry itself is never mutated)."""
    try:
        factory = POLICY_CONFIGS[name]
    except KeyError:
        raise ValueError(f"unknown policy config {name!r}; known: {', '.join(sorted(POLICY_CONFIGS))}") from None
    return copy.deepcopy(factory())
