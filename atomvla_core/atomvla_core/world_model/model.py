"""LatentWorldModel: encoder J + predictor W + joint-space normalisation, and its checkpoint.

Checkpoint directory (no pickle anywhere):
  config.json          {"format": "atomvla-world-model", "version": 1, "config": ..., "train": ...}
  model.safetensors    predictor weights
  encoder.safetensors  V-JEPA2 weights, only when the encoder is not loaded from a pretrained dir
                       (tiny / random-init encoders must travel with the predictor trained on them)
  normalization.json   per-joint mean and std (14-D order of JOINT_NAMES) of states and actions
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from atomvla_core.world_model.config import WorldModelConfig
from atomvla_core.world_model.encoder import LatentEncoder
from atomvla_core.world_model.predictor import ActionConditionedPredictor

FORMAT = "atomvla-world-model"
VERSION = 1


@dataclass(frozen=True)
class JointNormalization:
    """q_norm = (q - mean) / std, per joint. std is floored at 1 % of the joint's range so a joint
    that never moves in the data does not blow up normalised deviations."""

    mean: np.ndarray  # (14,)
    std: np.ndarray  # (14,)

    @staticmethod
    def fit(states: np.ndarray, actions: np.ndarray) -> "JointNormalization":
        from atomvla_core.robot import load_joint_limits

        q = np.concatenate([states.reshape(-1, states.shape[-1]), actions.reshape(-1, actions.shape[-1])], 0)
        lim = load_joint_limits()
        floor = 0.01 * (lim.upper - lim.lower)
        return JointNormalization(mean=q.mean(0), std=np.maximum(q.std(0), floor))

    def normalize(self, q: torch.Tensor) -> torch.Tensor:
        mean = torch.as_tensor(self.mean, dtype=q.dtype, device=q.device)
        std = torch.as_tensor(self.std, dtype=q.dtype, device=q.device)
        return (q - mean) / std

    def to_json(self) -> dict[str, list[float]]:
        return {"mean": [float(x) for x in self.mean], "std": [float(x) for x in self.std]}

    @staticmethod
    def from_json(d: dict[str, Any]) -> "JointNormalization":
        return JointNormalization(mean=np.asarray(d["mean"], float), std=np.asarray(d["std"], float))


class LatentWorldModel(torch.nn.Module):
    def __init__(
        self,
        config: WorldModelConfig,
        norm: JointNormalization,
        encoder_state: dict[str, torch.Tensor] | None = None,
        encoder: LatentEncoder | None = None,
    ) -> None:
        """`encoder`: an already built frozen encoder of `config.encoder` to share (no second copy)."""
        super().__init__()
        self.config = config
        self.norm = norm
        self.encoder = encoder if encoder is not None else LatentEncoder(config.encoder, state_dict=encoder_state)
        self.predictor = ActionConditionedPredictor(
            config.predictor, self.encoder.latent_dim, self.encoder.tokens_per_frame
        )

    @property
    def horizon(self) -> int:
        return self.config.predictor.horizon

    def predict_end(self, z0: torch.Tensor, state: torch.Tensor, chunks: torch.Tensor) -> torch.Tensor:
        """Batched z_hat_{t+N}. z0 (B, P, D) or (P, D) broadcast to B; state (B, 14) or (14,) and
        chunks (B, N, 14) in raw joint units (radians, gripper 0..100) -> (B, P, D)."""
        B = chunks.shape[0]
        dev = next(self.predictor.parameters()).device
        chunks = chunks.to(dev, torch.float32)
        if z0.ndim == 2:
            z0 = z0[None].expand(B, -1, -1)
        if state.ndim == 1:
            state = state[None].expand(B, -1)
        s = self.norm.normalize(state.to(dev, torch.float32))
        a = self.norm.normalize(chunks)
        return self.predictor.predict_end(z0.to(dev, torch.float32), s, a)

    # ---- checkpoint ---------------------------------------------------------------------------
    def save(self, out: str | Path, train_info: dict[str, Any] | None = None) -> Path:
        from safetensors.torch import save_file

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        doc = {"format": FORMAT, "version": VERSION, "config": self.config.to_json(), "train": train_info or {}}
        (out / "config.json").write_text(json.dumps(doc, indent=2))
        (out / "normalization.json").write_text(json.dumps(self.norm.to_json(), indent=2))
        save_file(
            {k: v.detach().contiguous() for k, v in self.predictor.state_dict().items()}, str(out / "model.safetensors")
        )
        if not self.config.encoder.pretrained_dir:
            save_file(self.encoder.encoder_state_dict(), str(out / "encoder.safetensors"))
        return out

    @staticmethod
    def load(path: str | Path, map_location: str | torch.device = "cpu") -> "LatentWorldModel":
        from safetensors.torch import load_file

        path = Path(path)
        cfg_file = path / "config.json"
        if not cfg_file.is_file():
            raise FileNotFoundError(
                f"{path} is not a world-model checkpoint (no config.json); train one with `atomvla train world-model`"
            )
        pickles = [p.name for p in path.iterdir() if p.suffix in {".pt", ".pth", ".bin", ".pkl", ".ckpt"}]
        if not (path / "model.safetensors").is_file():
            extra = f" (found {pickles}; pickle files are refused: they can run arbitrary code)" if pickles else ""
            raise FileNotFoundError(f"{path}: no model.safetensors{extra}")
        doc = json.loads(cfg_file.read_text())
        if doc.get("format") != FORMAT:
            raise ValueError(
                f"{cfg_file}: format {doc.get('format')!r} is not {FORMAT!r} (is this a policy checkpoint?)"
            )
        config = WorldModelConfig.from_json(doc["config"])
        norm = JointNormalization.from_json(json.loads((path / "normalization.json").read_text()))
        enc_state = None
        if not config.encoder.pretrained_dir:
            enc_file = path / "encoder.safetensors"
            if not enc_file.is_file():
                raise FileNotFoundError(f"{path}: the encoder is not pretrained, so encoder.safetensors must be there")
            enc_state = load_file(str(enc_file))
        wm = LatentWorldModel(config, norm, encoder_state=enc_state)
        wm.predictor.load_state_dict(load_file(str(path / "model.safetensors")))
        wm.train_info = doc.get("train", {})
        return wm.to(map_location).eval()
