"""World-model configurations: the frozen V-JEPA2 encoder J and the action-conditioned predictor W.

A named registry (`WORLD_MODEL_CONFIGS`) in the openpi style: `tiny` builds everything from code
(random but seeded encoder weights, saved with the checkpoint) so tests run offline on CPU;
`vitl-256` is the paper-scale setting (ViT-L/16 at 256 px from a local directory, a 24-layer,
1024-wide predictor as in V-JEPA 2-AC).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any


@dataclass(frozen=True)
class EncoderConfig:
    """The frozen V-JEPA2 encoder. With `pretrained_dir` set, the architecture fields are read from
    that directory's config.json (local files only) and the values here are ignored."""

    crop_size: int = 256
    patch_size: int = 16
    tubelet_size: int = 2
    hidden_size: int = 1024
    num_hidden_layers: int = 24
    num_attention_heads: int = 16
    mlp_ratio: float = 4.0
    pretrained_dir: str | None = None
    # Cameras encoded, in this order; their tokens are concatenated along the token axis.
    cameras: tuple[str, ...] = ("head",)
    # Seed of the random initialisation when there is no pretrained_dir (tests, tiny).
    init_seed: int = 0
    # Batch size of the encoder forward when encoding an episode.
    encode_batch: int = 16

    @property
    def tokens_per_camera(self) -> int:
        return (self.crop_size // self.patch_size) ** 2

    @property
    def tokens_per_frame(self) -> int:
        return self.tokens_per_camera * len(self.cameras)


@dataclass(frozen=True)
class PredictorConfig:
    """V-JEPA 2-AC style predictor. The N-step chunk is sub-sampled into `num_blocks` time blocks of
    `horizon // num_blocks` consecutive actions each (see predictor.py for why)."""

    depth: int = 24
    width: int = 1024
    heads: int = 16
    mlp_ratio: float = 4.0
    horizon: int = 10  # N, the action-chunk length the policy emits
    num_blocks: int = 5
    action_dim: int = 14
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.num_blocks < 1 or self.horizon % self.num_blocks:
            raise ValueError(
                f"predictor horizon {self.horizon} must be a positive multiple of num_blocks {self.num_blocks}"
            )
        if self.width % self.heads:
            raise ValueError(f"predictor width {self.width} must be divisible by heads {self.heads}")

    @property
    def block_len(self) -> int:
        return self.horizon // self.num_blocks


@dataclass(frozen=True)
class WorldModelConfig:
    name: str
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    predictor: PredictorConfig = field(default_factory=PredictorConfig)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["encoder"]["cameras"] = list(self.encoder.cameras)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> "WorldModelConfig":
        enc = dict(d["encoder"])
        enc["cameras"] = tuple(enc["cameras"])
        return WorldModelConfig(
            name=d["name"], encoder=EncoderConfig(**enc), predictor=PredictorConfig(**d["predictor"])
        )

    def with_overrides(
        self,
        *,
        horizon: int | None = None,
        num_blocks: int | None = None,
        cameras: tuple[str, ...] | None = None,
        pretrained_dir: str | None = None,
    ) -> "WorldModelConfig":
        pred, enc = self.predictor, self.encoder
        if horizon is not None or num_blocks is not None:
            pred = replace(pred, horizon=horizon or pred.horizon, num_blocks=num_blocks or pred.num_blocks)
        if cameras is not None:
            enc = replace(enc, cameras=tuple(cameras))
        if pretrained_dir is not None:
            enc = replace(enc, pretrained_dir=pretrained_dir)
        return replace(self, encoder=enc, predictor=pred)


WORLD_MODEL_CONFIGS: dict[str, WorldModelConfig] = {
    # 64 px -> 4x4 = 16 tokens of width 64; a 2-layer, 64-wide predictor; a 10-step chunk in 2 blocks.
    "tiny": WorldModelConfig(
        name="tiny",
        encoder=EncoderConfig(crop_size=64, hidden_size=64, num_hidden_layers=2, num_attention_heads=4, mlp_ratio=2.0),
        predictor=PredictorConfig(depth=2, width=64, heads=4, mlp_ratio=2.0, horizon=10, num_blocks=2),
    ),
    # Paper scale: V-JEPA 2 ViT-L/16 at 256 px (256 tokens x 1024 per camera), V-JEPA 2-AC predictor.
    "vitl-256": WorldModelConfig(
        name="vitl-256",
        encoder=EncoderConfig(),
        predictor=PredictorConfig(),
    ),
}


def get_world_model_config(name: str) -> WorldModelConfig:
    try:
        return WORLD_MODEL_CONFIGS[name]
    except KeyError:
        raise ValueError(f"unknown world-model config {name!r}; choose one of {sorted(WORLD_MODEL_CONFIGS)}") from None
