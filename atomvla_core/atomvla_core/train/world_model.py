"""Training the latent world model W_theta on episode datasets (`atomvla train world-model`).

The encoder is frozen, so every episode frame is encoded once (LatentCache, optionally on disk)
and training only runs the predictor: loss = L1 teacher forcing + rollout_weight * L1 rollout
(V-JEPA 2-AC), AdamW, linear warm-up, gradient clipping. Whole episodes are held out for
validation. Writes the checkpoint directory (model.py) and metrics.jsonl next to it; the final
diagnostics (validation L1, reward ranking accuracy) go into both.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import torch

from atomvla_core.data.episode import Episode
from atomvla_core.world_model.config import WorldModelConfig, get_world_model_config
from atomvla_core.world_model.diagnostics import ranking_accuracy, validation_l1
from atomvla_core.world_model.encoder import LatentCache, LatentEncoder
from atomvla_core.world_model.losses import WorldModelLosses, world_model_losses
from atomvla_core.world_model.model import JointNormalization, LatentWorldModel
from atomvla_core.world_model.samples import all_states, make_batch, split_episodes


@dataclass(frozen=True)
class WorldModelTrainConfig:
    steps: int = 1000
    batch_size: int = 64
    lr: float = 1e-3
    weight_decay: float = 0.04  # V-JEPA 2-AC's setting
    warmup_steps: int = 20
    rollout_weight: float = 1.0
    grad_clip: float = 1.0
    val_fraction: float = 0.15
    eval_every: int = 0  # 0: evaluate only at the end
    log_every: int = 10
    ranking_states: int = 128
    ranking_perturbed: int = 8
    ranking_sigma: float = 1.0
    seed: int = 0
    device: str = "cpu"
    cache_dir: str | None = None
    progress: bool = True
    # Steps between checkpoints that a later run can continue (--resume: weights, optimizer, RNG,
    # the step); 0: at the end only. Every step's batch is drawn from (seed, step), so an
    # interrupted-and-resumed run equals an uninterrupted one.
    save_every: int = 0


TRAIN_STATE_DIR = "train_state"


def _lr_at(step: int, cfg: WorldModelTrainConfig) -> float:
    """Linear warm-up, then cosine decay to 10 % of the peak."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    p = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, p))))


def encode_episodes(
    cache: LatentCache, episodes: Iterable[Episode], progress: bool = True
) -> tuple[list[Episode], list[torch.Tensor]]:
    """Encode every frame once; returns the episodes without their images (only the latents are
    needed from here on, and real episodes hold GBs of pixels) and their latents (T, P, D)."""
    it = episodes
    if progress:
        from tqdm import tqdm

        it = tqdm(episodes, desc="encode episodes (V-JEPA2)", unit="ep")
    light, latents = [], []
    for ep in it:
        latents.append(cache.get(ep))
        light.append(dataclasses.replace(ep, images={}))
    return light, latents


def train_world_model(
    wm_config: WorldModelConfig,
    episodes: Iterable[Episode],
    cfg: WorldModelTrainConfig,
    out: str | Path | None = None,
    resume: bool = False,
    training_data: dict | None = None,
) -> tuple[LatentWorldModel, dict[str, Any]]:
    """Train W_theta; returns the model and its final diagnostics (also saved under `out`).
    resume: continue the run saved in `out` (cfg.save_every checkpoints) up to cfg.steps."""
    from atomvla_core.train.train_state import load_train_state, save_train_state

    if resume and (out is None or not (Path(out) / TRAIN_STATE_DIR).is_dir()):
        raise FileNotFoundError(
            f"--resume: {out} holds no resumable world-model run (no {TRAIN_STATE_DIR}/; train with --save-every N)"
        )
    torch.manual_seed(cfg.seed)
    dev = torch.device(cfg.device)
    encoder = LatentEncoder(wm_config.encoder).to(dev)
    cache = LatentCache(encoder, cfg.cache_dir)
    episodes, latents = encode_episodes(cache, episodes, progress=cfg.progress)
    if not episodes:
        raise ValueError("no episodes to train the world model on")
    short = [i for i, ep in enumerate(episodes) if len(ep) < 2]
    if short:
        raise ValueError(f"episodes {short[:5]} have fewer than 2 frames; nothing to predict")

    train_ids, val_ids = split_episodes(len(episodes), cfg.val_fraction, cfg.seed)
    tr_eps = [episodes[i] for i in train_ids]
    tr_lat = [latents[i] for i in train_ids]
    va_eps = [episodes[i] for i in val_ids] or tr_eps
    va_lat = [latents[i] for i in val_ids] or tr_lat
    norm = JointNormalization.fit(np.concatenate([e.state for e in tr_eps]), np.concatenate([e.action for e in tr_eps]))

    wm = LatentWorldModel(wm_config, norm, encoder=encoder).to(dev)
    opt = torch.optim.AdamW(wm.predictor.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    names = [n for n, _ in wm.predictor.named_parameters()]
    index = all_states(tr_eps)

    out = Path(out) if out is not None else None
    start = 0
    if resume:
        assert out is not None
        saved = LatentWorldModel.load(out, map_location=dev)
        wm.predictor.load_state_dict(saved.predictor.state_dict())
        state = load_train_state(out / TRAIN_STATE_DIR, opt, names)
        if state.get("trainer") != "world_model" or state.get("train_config", {}).get("seed") != cfg.seed:
            raise ValueError(f"--resume: {out} was not saved by `train world-model` with --seed {cfg.seed}")
        start = int(state["step"])
    metrics_f = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if resume:  # keep the records of the steps already done, drop any after the checkpoint
            kept = [
                ln
                for ln in (out / "metrics.jsonl").read_text().splitlines()
                if "step" in json.loads(ln) and not json.loads(ln).get("final") and json.loads(ln)["step"] < start
            ]
            (out / "metrics.jsonl").write_text("".join(ln + "\n" for ln in kept))
        metrics_f = open(out / "metrics.jsonl", "a")

    def checkpoint(step_done: int) -> None:
        assert out is not None
        wm.save(
            out, train_info={"train_config": asdict(cfg), "trained_steps": step_done, "training_data": training_data}
        )
        save_train_state(
            out / TRAIN_STATE_DIR, opt, names, step_done, extra={"trainer": "world_model", "train_config": asdict(cfg)}
        )

    def log(rec: dict[str, Any]) -> None:
        if metrics_f is not None:
            metrics_f.write(json.dumps(rec) + "\n")
            metrics_f.flush()

    steps = range(start, cfg.steps)
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(steps, desc="train world model", unit="step", initial=start, total=cfg.steps)
        steps = bar
    t0 = time.perf_counter()
    wm.predictor.train()
    for step in steps:
        lr = _lr_at(step, cfg)
        for g in opt.param_groups:
            g["lr"] = lr
        rng = np.random.default_rng([cfg.seed, step])  # the step's draw: resumable, order-free
        picks = rng.choice(len(index), min(cfg.batch_size, len(index)), replace=len(index) < cfg.batch_size)
        batch = make_batch(tr_eps, tr_lat, [index[i] for i in picks], wm_config.predictor)
        losses = world_model_losses(wm, batch)
        loss = losses.teacher_forcing + cfg.rollout_weight * losses.rollout
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = float(torch.nn.utils.clip_grad_norm_(wm.predictor.parameters(), cfg.grad_clip))
        opt.step()
        if step % cfg.log_every == 0 or step == cfg.steps - 1:
            losses = WorldModelLosses(
                *(
                    x.detach()
                    for x in (losses.teacher_forcing, losses.rollout, losses.rollout_final, losses.copy_baseline)
                )
            )
            rec = {
                "step": step,
                "loss": loss.item(),
                "l1_teacher_forcing": float(losses.teacher_forcing),
                "l1_rollout": float(losses.rollout),
                "l1_final": float(losses.rollout_final),
                "l1_copy_baseline": float(losses.copy_baseline),
                "grad_norm": gnorm,
                "lr": lr,
                "elapsed_s": time.perf_counter() - t0,
            }
            log(rec)
            if bar is not None:
                bar.set_postfix(tf=f"{rec['l1_teacher_forcing']:.3f}", roll=f"{rec['l1_rollout']:.3f}")
        if cfg.eval_every and step and step % cfg.eval_every == 0:
            wm.predictor.eval()
            log({"step": step, **validation_l1(wm, va_eps, va_lat, seed=cfg.seed)})
            wm.predictor.train()
        if out is not None and cfg.save_every and (step + 1) % cfg.save_every == 0 and step + 1 < cfg.steps:
            checkpoint(step + 1)
    wm.predictor.eval()

    final = {
        "step": cfg.steps,
        **validation_l1(wm, va_eps, va_lat, seed=cfg.seed),
        **ranking_accuracy(
            wm,
            va_eps,
            va_lat,
            n_states=cfg.ranking_states,
            n_perturbed=cfg.ranking_perturbed,
            sigma=cfg.ranking_sigma,
            seed=cfg.seed,
        ),
        "train_episodes": len(tr_eps),
        "val_episodes": len(val_ids),
    }
    log({"final": True, **final})
    if metrics_f is not None:
        metrics_f.close()
    if out is not None:
        wm.save(out, train_info={"train_config": asdict(cfg), "diagnostics": final, "training_data": training_data})
        if cfg.save_every:
            save_train_state(
                out / TRAIN_STATE_DIR,
                opt,
                names,
                cfg.steps,
                extra={"trainer": "world_model", "train_config": asdict(cfg)},
            )
    return wm, final


def open_dataset(dataset: str | Path, cameras: tuple[str, ...] | None = None):
    """A LeRobot v3 dataset directory as a lazy Sequence[Episode] at its recorded size (the world model
    and GRPO encode each frame once into their latent cache; SFT loads through train/datasets.py)."""
    from atomvla_core.data.lerobot import read_dataset

    path = Path(dataset)
    if not path.exists():
        raise FileNotFoundError(f"dataset {path} does not exist; export one with `atomvla dataset export`")
    return read_dataset(path, cameras=list(cameras) if cameras else None)


def run_world_model_training(
    config: str,
    out: str | Path,
    steps: int,
    dataset: str | Path | None = None,
    synthetic: bool = False,
    synthetic_episodes: int = 24,
    horizon: int | None = None,
    num_blocks: int | None = None,
    cameras: tuple[str, ...] | None = None,
    encoder_dir: str | None = None,
    resume: bool = False,
    **train_overrides: Any,
) -> dict[str, Any]:
    """The CLI's entry point: builds the episodes and configs, trains (or continues, `resume`), saves;
    returns diagnostics."""
    if (dataset is None) == (not synthetic):
        raise ValueError("give exactly one of --dataset DATASET or --synthetic")
    wm_cfg = get_world_model_config(config).with_overrides(
        horizon=horizon, num_blocks=num_blocks, cameras=cameras, pretrained_dir=encoder_dir
    )
    if synthetic:
        from atomvla_core.world_model.synthetic import synthetic_episodes as make

        episodes = make(
            synthetic_episodes,
            seed=train_overrides.get("seed") or 0,
            image_size=wm_cfg.encoder.crop_size,
            cameras=wm_cfg.encoder.cameras,
        )
    else:
        episodes = open_dataset(dataset, wm_cfg.encoder.cameras)
    cfg = WorldModelTrainConfig(steps=steps, **{k: v for k, v in train_overrides.items() if v is not None})
    from atomvla_core.data.lerobot import dataset_training_data

    record = {"sources": ["synthetic"]} if synthetic else dataset_training_data(dataset)
    _, final = train_world_model(wm_cfg, episodes, cfg, out, resume=resume, training_data=record)
    return final
