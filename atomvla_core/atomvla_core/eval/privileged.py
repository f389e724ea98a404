"""The privileged baseline of `atomvla eval sim --policy privileged`: perception vs control.

The project's DiT flow-matching head (model/action_head.py, unchanged) cross-attends to three
tokens built from ground-truth object poses instead of Qwen3-VL features, plus s_t as usual:
    cube  [x, y, z, sin 4 yaw, cos 4 yaw]   (the grasp is symmetric under 90 deg turns of the cube)
    bowl  [x, y, z]
    arm   one-hot [left, right]            (which arm the layout chose)
Trained with the same flow-matching loss (model/flow.py) on the scripted expert's actions. Its
success rate against the oracle's says how much the execution path loses when actions are
learned but perception is perfect; against the VLA's, how much perception costs.

Data (generate_expert_data) come straight from the expert in SimRobot without rendering: per
seed, plan from the settled state (as `atomvla sim collect` does), command target k at frame k
(15 Hz), hold the last one for `settle_s`; record the features, the measured joints and the
target per frame; keep the episodes the sim's success check passes. Sample t: a_{t:t+N} with the
episode's last target repeated past its end (Episode.action_chunk).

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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from atomvla_core.model.action_head import DiTActionHead
from atomvla_core.model.config import ActionHeadConfig
from atomvla_core.model.flow import EulerSampler, flow_matching_loss, interpolate
from atomvla_core.model.normalization import Normalizer
from atomvla_core.robot.spec import ACTION_DIM

from .oracle import pose_matrix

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


# ---------------------------------------------------------------- data
@dataclass
class ExpertData:
    """Frames of successful expert episodes, concatenated; episode e is rows starts[e]:starts[e+1]."""

    features: np.ndarray  # (M, 10)
    state: np.ndarray  # (M, 14)
    action: np.ndarray  # (M, 14) the target commanded at the frame
    episode_index: np.ndarray  # (M,)
    seeds: list[int]  # of the kept episodes
    task: str
    perturbation: str
    rate_hz: float
    failed_seeds: list[int] = field(default_factory=list)  # planning failed or the check did not pass

    def __len__(self) -> int:
        return len(self.state)

    def chunk_indices(self, rows: np.ndarray, horizon: int) -> np.ndarray:
        """(B, horizon) row indices of a_{t:t+N}, the episode's last row repeated past its end."""
        ends = np.searchsorted(self.episode_index, self.episode_index[rows], side="right") - 1
        return np.minimum(rows[:, None] + np.arange(horizon)[None], ends[:, None])

    def training_data(self) -> dict:
        """The checkpoint's provenance record (data/provenance.py's format)."""
        return {
            "task": self.task,
            "seeds": sorted(self.seeds),
            "perturbations": [self.perturbation],
            "episodes": len(self.seeds),
            "sources": ["scripted_expert"],
        }


def generate_expert_data(
    seeds: Sequence[int],
    task: str = "cube_to_bowl",
    perturbation: str = "none",
    rate_hz: float = 15.0,
    settle_s: float = 1.0,
    progress: bool = True,
) -> ExpertData:
    """Run the expert in the sim for each seed (no rendering) and record FEATURE_NAMES, joints and targets."""
    from tqdm import tqdm

    from atomvla_core.sim import SimConfig, SimRobot, get_task
    from atomvla_core.sim.expert import ExpertConfig, PickPlaceExpert, PlanningError

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("generate_expert_data: give at least one seed")
    t = get_task(task)
    sim = SimRobot(SimConfig())
    expert = PickPlaceExpert(config=ExpertConfig(rate_hz=rate_hz))
    per = 1.0 / (rate_hz * sim.config.timestep)  # physics steps per frame (fractional: frame k at ceil(k * per))
    feats, states, actions, epi, kept, failed = [], [], [], [], [], []
    try:
        for seed in tqdm(seeds, desc=f"expert data {task}", unit="ep", disable=not progress):
            obs = sim.reset(task, seed, perturbation, render=False)
            lay = sim.layout
            poses = sim.object_poses()
            try:
                plan = expert.plan(
                    obs.joint_position,
                    lay.arm,
                    pose_matrix(poses[t.moved_object]),
                    pose_matrix(poses[t.target_object]),
                    torso=sim.torso_position(),
                )
            except PlanningError:
                failed.append(seed)
                continue
            targets = np.asarray(plan.targets)
            n = len(targets) + int(round(settle_s * rate_hz))
            f, s, a = np.empty((n, NUM_FEATURES)), np.empty((n, ACTION_DIM)), np.empty((n, ACTION_DIM))
            step = 0
            for k in range(n):
                nxt = int(math.ceil(k * per - 1e-6))
                if nxt > step:
                    sim.advance(nxt - step)
                    step = nxt
                f[k] = ground_truth_features(sim.object_poses(), lay.arm, task)
                s[k] = sim.joint_position()
                a[k] = targets[min(k, len(targets) - 1)]
                sim.set_targets(a[k])
            sim.advance(int(math.ceil(n * per)) - step)
            if not sim.is_success():
                failed.append(seed)
                continue
            feats.append(f)
            states.append(s)
            actions.append(a)
            epi.append(np.full(n, len(kept)))
            kept.append(seed)
    finally:
        sim.close()
    if not kept:
        raise RuntimeError(
            f"no expert episode of {task} succeeded on seeds {seeds[0]}..{seeds[-1]}; nothing to train on"
        )
    return ExpertData(
        np.concatenate(feats),
        np.concatenate(states),
        np.concatenate(actions),
        np.concatenate(epi),
        kept,
        task,
        perturbation,
        rate_hz,
        failed,
    )


# ---------------------------------------------------------------- training
@dataclass(frozen=True)
class PrivilegedTrainConfig:
    steps: int = 3000
    batch_size: int = 64
    lr: float = 1e-3  # AdamW peak; cosine to lr_final_fraction * lr after a linear warm-up
    lr_final_fraction: float = 0.05
    warmup_steps: int = 100
    weight_decay: float = 1e-4
    repeats: int = 2  # (tau, eps) draws per sample (method.md's repeated diffusion steps)
    grad_clip: float = 1.0
    log_every: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.repeats < 1:
            raise ValueError("steps, batch_size and repeats must be >= 1")
        if not self.lr > 0:
            raise ValueError(f"lr {self.lr}: must be > 0")


@dataclass
class PrivilegedTrainResult:
    checkpoint: Path | None
    losses: list[float]  # per logged step (mean over the logging window)
    wall_s: float
    policy: "PrivilegedPolicy | None" = None


def _feature_stats(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    offset, scale = np.zeros(NUM_FEATURES), np.ones(NUM_FEATURES)
    offset[_POSITION_DIMS] = features[:, _POSITION_DIMS].mean(axis=0)
    scale[_POSITION_DIMS] = np.maximum(features[:, _POSITION_DIMS].std(axis=0), 1e-3)  # a fixed height stays finite
    return offset, scale


def train_privileged(
    data: ExpertData,
    out: str | Path | None,
    cfg: PrivilegedTrainConfig = PrivilegedTrainConfig(),
    model_config: PrivilegedModelConfig = PrivilegedModelConfig(),
    *,
    progress: bool = True,
    overwrite: bool = False,
) -> PrivilegedTrainResult:
    """Flow-matching training on `data`; writes the checkpoint to `out` (None: in memory only).
    result.policy is the trained PrivilegedPolicy either way."""
    from tqdm import tqdm

    if out is not None:
        out = Path(out)
        if out.exists() and (not out.is_dir() or any(out.iterdir())) and not (overwrite and _is_privileged(out)):
            raise FileExistsError(
                f"--out {out} exists"
                + (
                    " (pass --overwrite to replace it)"
                    if _is_privileged(out)
                    else " and is not a privileged checkpoint; choose a new or empty directory"
                )
            )
    t_start = time.perf_counter()
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    norm = Normalizer.fit(data.state, data.action)
    f_off, f_scale = _feature_stats(data.features)
    feats = torch.as_tensor((data.features - f_off) / f_scale, dtype=torch.float32)
    state = torch.as_tensor(norm.normalize_state(data.state), dtype=torch.float32)
    action = torch.as_tensor(norm.normalize_action(data.action), dtype=torch.float32)
    model = PrivilegedModel(model_config)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    N, R = model_config.head.chunk_size, cfg.repeats
    losses, window = [], []
    bar = tqdm(range(cfg.steps), desc="train privileged", unit="step", disable=not progress, dynamic_ncols=True)
    for step in bar:
        if step < cfg.warmup_steps:
            lr = cfg.lr * (step + 1) / cfg.warmup_steps
        else:
            p = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
            lr = cfg.lr * (cfg.lr_final_fraction + (1 - cfg.lr_final_fraction) * 0.5 * (1 + math.cos(math.pi * p)))
        for g in opt.param_groups:
            g["lr"] = lr
        rows = rng.integers(0, len(data), cfg.batch_size)
        chunk = torch.as_tensor(data.chunk_indices(rows, N))
        rows_t = torch.as_tensor(rows).repeat_interleave(R)
        a = action[chunk].repeat_interleave(R, dim=0)
        loss = model.loss(feats[rows_t], state[rows_t], a, torch.randn_like(a), torch.rand(len(rows_t)))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        window.append(float(loss.detach()))
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            losses.append(float(np.mean(window)))
            window = []
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
    model.eval()
    policy = PrivilegedPolicy(model, norm, f_off, f_scale, data.task, data.rate_hz)
    meta = {
        "trained_steps": cfg.steps,
        "training_data": data.training_data(),
        "train_config": dataclasses.asdict(cfg),
        "data_frames": len(data),
        "failed_seeds": data.failed_seeds,
    }
    path = (
        policy.save(
            out,
            metadata=meta,
            metrics=[{"step": min((i + 1) * cfg.log_every, cfg.steps), "loss": v} for i, v in enumerate(losses)],
        )
        if out is not None
        else None
    )
    return PrivilegedTrainResult(path, losses, time.perf_counter() - t_start, policy)


# ---------------------------------------------------------------- the eval policy + checkpoints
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
