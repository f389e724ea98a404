"""Training of the privileged baseline (model/privileged.py; scripts/train_privileged.py).

Data (generate_expert_data) come straight from the expert in SimRobot without rendering: per
seed, plan from the settled state (as `atomvla sim collect` does), command target k at frame k
(15 Hz), hold the last one for `settle_s`; record the features, the measured joints and the
target per frame; keep the episodes the sim's success check passes. Sample t: a_{t:t+N} with the
episode's last target repeated past its end (Episode.action_chunk).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.privileged import (
    _POSITION_DIMS,
    NUM_FEATURES,
    PrivilegedModel,
    PrivilegedModelConfig,
    PrivilegedPolicy,
    _is_privileged,
    ground_truth_features,
)
from atomvla_core.robot.spec import ACTION_DIM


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
    from atomvla_core.sim.expert import PickPlaceExpert, PlanningError
    from atomvla_core.sim.tasks import PickPlaceTask

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("generate_expert_data: give at least one seed")
    t = get_task(task)
    if not isinstance(t, PickPlaceTask):
        raise ValueError(
            f"{task}: the privileged features describe an object and a container (pick-and-place tasks only)"
        )
    sim = SimRobot(SimConfig())
    expert = PickPlaceExpert(config=t.expert_config(rate_hz=rate_hz))
    per = 1.0 / (rate_hz * sim.config.timestep)  # physics steps per frame (fractional: frame k at ceil(k * per))
    feats, states, actions, epi, kept, failed = [], [], [], [], [], []
    try:
        for seed in tqdm(seeds, desc=f"expert data {task}", unit="ep", disable=not progress):
            obs = sim.reset(task, seed, perturbation, render=False)
            lay = sim.layout
            poses = sim.object_poses()
            try:
                aim, target = t.expert_poses(poses)
                plan = expert.plan(obs.joint_position, lay.arm, aim, target, torso=sim.torso_position())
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
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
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
