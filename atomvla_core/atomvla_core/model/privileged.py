"""The privileged baseline's model and policy (`atomvla eval sim --policy privileged`): perception vs control.

The project's DiT flow-matching head (model/action_head.py, unchanged) cross-attends to three
tokens built from ground-truth object poses instead of Qwen3-VL features, plus s_t as usual:
    cube  [x, y, z, sin 4 yaw, cos 4 yaw]   (the grasp is symmetric under 90 deg turns of the cube)
    bowl  [x, y, z]
    arm   one-hot [left, right]            (which arm the layout chose)
Trained with the same flow-matching loss (model/flow.py) on the scripted expert's actions
(train/privileged.py). Its success rate against the oracle's says how much the execution path
loses when actions are learned but perception is perfect; against the VLA's, how much perception
costs.

Checkpoint (a directory, no pickle, like model/checkpoint.py):
    config.json          {"format": "atomvla-privileged-policy", "format_version": 1, "model": ...,
                          "features": {offset, scale}, "rate_hz", "trained_steps", "training_data"}
    model.safetensors    token encoders + head.*
    normalization.json   state/action statistics (model/normalization.py)
    metrics.jsonl        loss per logged step
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from atomvla_core.model.action_head import DiTActionHead
from atomvla_core.model.config import ActionHeadConfig
from atomvla_core.model.flow import EulerSampler, flow_matching_loss, interpolate
from atomvla_core.model.normalization import Normalizer
from atomvla_core.robot.spec import ACTION_DIM

from atomvla_core.sim.tasks import pose_matrix  # the expert's pose convention

FORMAT = "atomvla-privileged-policy"
FORMAT_VERSION = 1
FEATURE_NAMES = (
    "cube_x",
    "cube_y",
    "cube_z",
    "cube_sin4yaw",
    "cube_cos4yaw",
    "bowl_x",
    "bowl_y",
    "bowl_z",
    "arm_left",
    "arm_right",
)
NUM_FEATURES = len(FEATURE_NAMES)
TOKENS = {"cube": slice(0, 5), "bowl": slice(5, 8), "arm": slice(8, 10)}
_POSITION_DIMS = [0, 1, 2, 5, 6, 7]  # standardised; sin/cos and the one-hot are already O(1)


# ---------------------------------------------------------------- features
def ground_truth_features(object_poses: dict[str, np.ndarray], arm: str, task: str = "cube_to_bowl") -> np.ndarray:
    """(10,) features of FEATURE_NAMES from SimRobot.object_poses() and the layout's arm."""
    from atomvla_core.sim.tasks import get_task

    t = get_task(task)
    cube, bowl = object_poses[t.moved_object], object_poses[t.target_object]
    R = pose_matrix(cube)[:3, :3]
    yaw = math.atan2(R[1, 0], R[0, 0])
    if arm not in ("left", "right"):
        raise ValueError(f"arm {arm!r}: expected 'left' or 'right'")
    return np.array(
        [*cube[:3], math.sin(4 * yaw), math.cos(4 * yaw), *bowl[:3], arm == "left", arm == "right"], dtype=np.float64
    )


# ---------------------------------------------------------------- model
@dataclass(frozen=True)
class PrivilegedModelConfig:
    """Sizes of the privileged policy (tiny: trains in minutes on one CPU thread)."""

    head: ActionHeadConfig = ActionHeadConfig(width=64, depth=3, num_heads=4, chunk_size=10, time_embed_dim=64)
    token_width: int = 64  # width of the ground-truth tokens (the head's context_dim)
    num_steps: int = 10  # Euler steps at inference

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PrivilegedModelConfig":
        return cls(head=ActionHeadConfig(**d["head"]), token_width=int(d["token_width"]), num_steps=int(d["num_steps"]))


class PrivilegedModel(nn.Module):
    """Ground-truth tokens -> DiTActionHead context; the flow field A_phi(x_tau, tau; tokens, s_t)."""

    def __init__(self, config: PrivilegedModelConfig) -> None:
        super().__init__()
        self.config = config
        w = config.token_width
        self.token_in = nn.ModuleDict(
            {
                name: nn.Sequential(nn.Linear(s.stop - s.start, w), nn.SiLU(), nn.Linear(w, w))
                for name, s in TOKENS.items()
            }
        )
        self.head = DiTActionHead(config.head, context_dim=w)

    def context(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 10) normalised features -> projected context (B, 3, width) and its mask (all valid)."""
        tokens = torch.stack([self.token_in[name](features[:, s]) for name, s in TOKENS.items()], dim=1)
        mask = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)
        return self.head.project_context(tokens), mask

    def loss(
        self, features: torch.Tensor, state: torch.Tensor, actions: torch.Tensor, noise: torch.Tensor, tau: torch.Tensor
    ) -> torch.Tensor:
        ctx, mask = self.context(features)
        v = self.head(interpolate(actions, noise, tau), tau, state, ctx, mask)
        return flow_matching_loss(v, actions, noise)

    @torch.no_grad()
    def sample(
        self, features: torch.Tensor, state: torch.Tensor, noise: torch.Tensor, num_steps: int | None = None
    ) -> torch.Tensor:
        ctx, mask = self.context(features)
        return EulerSampler()(
            lambda x, tau: self.head(x, tau, state, ctx, mask), noise, num_steps or self.config.num_steps
        ).actions


def _is_privileged(path: Path) -> bool:
    try:
        return json.loads((path / "config.json").read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


class PrivilegedPolicy:
    """predict_chunk from ground truth read in SimEvaluator's hooks (reset_episode: arm; observe: poses)."""

    needs_images = False

    def __init__(
        self,
        model: PrivilegedModel,
        normalizer: Normalizer,
        feature_offset: np.ndarray,
        feature_scale: np.ndarray,
        task: str = "cube_to_bowl",
        rate_hz: float = 15.0,
    ) -> None:
        self.model = model.eval()
        self.normalizer = normalizer
        self.feature_offset = np.asarray(feature_offset, dtype=np.float64)
        self.feature_scale = np.asarray(feature_scale, dtype=np.float64)
        self.task = task  # what it was trained on (features use this task's object names)
        self.rate_hz = float(rate_hz)  # chunk step i is t_obs + i / rate_hz, as in its data
        self._arm: str | None = None
        self._task = task
        self._features: np.ndarray | None = None

    @property
    def chunk_size(self) -> int:
        return self.model.config.head.chunk_size

    def reset_episode(self, sim, layout) -> None:
        self._arm, self._task, self._features = layout.arm, layout.task, None

    def observe(self, sim) -> None:
        self._features = ground_truth_features(sim.object_poses(), self._arm or sim.layout.arm, self._task)

    def predict_chunk(
        self,
        images,
        state,
        instruction: str = "",
        subtask: str = "",
        *,
        seed: int | None = None,
        num_steps: int | None = None,
        features: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N, 14) chunk in robot units; `features` (FEATURE_NAMES) overrides what observe() read."""
        f = self._features if features is None else np.asarray(features, dtype=np.float64)
        if f is None:
            raise RuntimeError(
                "PrivilegedPolicy: no ground truth yet; call observe(sim) (SimEvaluator does) or pass features="
            )
        gen = torch.Generator().manual_seed(seed) if seed is not None else None
        noise = torch.randn((1, self.chunk_size, ACTION_DIM), generator=gen)
        x = torch.as_tensor(((f - self.feature_offset) / self.feature_scale)[None], dtype=torch.float32)
        s = torch.as_tensor(
            self.normalizer.normalize_state(np.asarray(state, dtype=np.float64)[None]), dtype=torch.float32
        )
        out = self.model.sample(x, s, noise, num_steps)
        return self.normalizer.unnormalize_action(out.double().numpy())[0]

    # -- persistence
    def save(self, path: str | Path, *, metadata: dict | None = None, metrics: list[dict] | None = None) -> Path:
        """Write the checkpoint directory (replaced atomically: a crash leaves the old one intact)."""
        from safetensors.torch import save_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            save_file(
                {k: v.detach().contiguous().cpu() for k, v in self.model.state_dict().items()},
                str(tmp / "model.safetensors"),
            )
            doc = {
                "format": FORMAT,
                "format_version": FORMAT_VERSION,
                "model": self.model.config.to_dict(),
                "features": {
                    "names": list(FEATURE_NAMES),
                    "offset": self.feature_offset.tolist(),
                    "scale": self.feature_scale.tolist(),
                },
                "task": self.task,
                "rate_hz": self.rate_hz,
                "parameters": sum(p.numel() for p in self.model.parameters()),
                **(metadata or {}),
            }
            (tmp / "config.json").write_text(json.dumps(doc, indent=1) + "\n")
            self.normalizer.save(tmp)
            if metrics:
                (tmp / "metrics.jsonl").write_text("".join(json.dumps(m) + "\n" for m in metrics))
            if path.exists():
                shutil.rmtree(path)
            tmp.rename(path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path) -> "PrivilegedPolicy":
        from safetensors.torch import load_file

        from atomvla_core.model.checkpoint import CheckpointError, refuse_pickles

        path = Path(path)
        if not (path / "config.json").is_file():
            raise CheckpointError(
                f"{path}: no config.json; not a privileged-policy checkpoint (train one with "
                "scripts/train_privileged.py)"
            )
        refuse_pickles(path)
        doc = json.loads((path / "config.json").read_text())
        if doc.get("format") != FORMAT:
            raise CheckpointError(
                f"{path}/config.json: format {doc.get('format')!r}, expected {FORMAT!r} "
                "(--policy privileged takes a checkpoint of scripts/train_privileged.py)"
            )
        if doc.get("format_version") != FORMAT_VERSION:
            raise CheckpointError(
                f"{path}/config.json: format_version {doc.get('format_version')}, this code reads {FORMAT_VERSION}"
            )
        try:
            model = PrivilegedModel(PrivilegedModelConfig.from_dict(doc["model"]))
            model.load_state_dict(load_file(str(path / "model.safetensors")))
            feats = doc["features"]
        except (KeyError, TypeError, RuntimeError, OSError) as e:
            raise CheckpointError(f"{path}: cannot rebuild the privileged policy ({e})") from None
        if list(feats.get("names", [])) != list(FEATURE_NAMES):
            raise CheckpointError(
                f"{path}: features {feats.get('names')} differ from this code's {list(FEATURE_NAMES)}"
            )
        return cls(
            model,
            Normalizer.load(path),
            np.asarray(feats["offset"]),
            np.asarray(feats["scale"]),
            doc.get("task", "cube_to_bowl"),
            float(doc.get("rate_hz", 15.0)),
        )
