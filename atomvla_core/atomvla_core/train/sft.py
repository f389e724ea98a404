"""Supervised fine-tuning of the AtomVLA policy with flow matching (method.md, "SFT").

AdamW (lr 5e-4), R repeated diffusion steps per batch (independent (tau, eps) draws sharing one
backbone pass), bf16 autocast on CUDA, gradient clipping, DDP over torchrun processes.

Determinism (what makes resume and DDP checkable): the global batch of step k is a slice of a
DistributedSampler permutation for epoch k // steps_per_epoch, and its noise and flow times come
from a generator seeded by (seed, k) for the whole global batch; each rank takes its interleaved
share. So a run's loss curve depends on (data, config, seed), not on how many processes ran it
or whether it was interrupted and resumed.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import time
from collections.abc import Iterator, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.utils.data import DataLoader, DistributedSampler
from torch.utils.data import Sampler as TorchSampler

from atomvla_core.data.episode import Episode
from atomvla_core.model.checkpoint import TRAIN_STATE_DIR, is_policy_checkpoint, load_policy, save_policy
from atomvla_core.model.config import PolicyConfig
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.train.distributed import (
    DistInfo,
    all_reduce_mean,
    barrier,
    full_state_dict,
    init_distributed,
    wrap_ddp,
    wrap_fsdp,
)
from atomvla_core.train.metrics import METRICS_FILE, MetricsLog
from atomvla_core.train.samples import EpisodeSampleDataset, SampleCollator
from atomvla_core.train.train_state import load_train_state, save_train_state
from atomvla_core.train.sharded_state import finish_sharded_state, load_sharded_state, read_strategy, save_sharded_state

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SFTConfig:
    steps: int = 1000  # total optimizer steps (a resumed run continues up to this)
    batch_size: int = 8  # per process (per GPU); the global batch is batch_size * world_size
    lr: float = 5e-4
    weight_decay: float = 0.01
    betas: tuple[float, float] = (0.9, 0.95)
    warmup_steps: int = 0  # linear warm-up from 0 to lr
    lr_schedule: str = "constant"  # after warm-up: "constant" or "cosine" (to 0 at `steps`)
    grad_clip: float = 1.0  # max global gradient norm (0 disables)
    diffusion_repeats: int = 4  # (tau, eps) draws per sample and step
    mixed_precision: str = "auto"  # "auto": bf16 autocast on CUDA, off on CPU (slow there); "bf16" | "off"
    save_every: int = 0  # steps between checkpoints (0: only at the end)
    log_every: int = 1
    seed: int = 0
    num_workers: int = 0  # DataLoader workers (processing runs in them)
    prefetch: int = 2  # batches each worker prepares ahead (DataLoader prefetch_factor)
    # frames decoded from the dataset's videos in the workers (data/video_frames.py); the workers
    # are then spawned, not forked: a fork of a process with running ffmpeg threads can deadlock
    stream: bool = False
    gradient_checkpointing: bool = False  # recompute backbone activations in backward (less memory, ~30% slower)
    # Std of Gaussian noise added to the normalised proprioceptive state s_t of every training
    # sample (0: off). Smooth demos make a_{t:t+N} predictable from s_t alone, so a policy can learn
    # to continue its own motion and ignore the images ("copycat"): fine open-loop on expert states,
    # drifting in closed loop. Noise on s_t makes the images the reliable cue for where to go.
    state_noise: float = 0.0
    # Probability that a training sample's state is replaced by zeros (the dataset mean once
    # normalised), so the head must read the arm's pose and the goal from the images alone.
    state_dropout: float = 0.0
    # Weight of the object-probe loss (model/object_probe.py: where the bowl and the cube are on the
    # table, read from the head's context; sim demos only). 0: off. Needs a policy config with
    # object_probe (train sft --object-loss sets it).
    object_loss_weight: float = 0.0
    # Warm start (a new run, not --resume): copy every weight of this checkpoint whose name and
    # shape match; only parameters the old model lacks and that start at zero (e.g. the head's
    # context positions) may be missing. The normaliser is refitted on this run's data.
    init_from: str | None = None
    # Stop (and save) once this many steps are done, without changing the lr schedule, which
    # stays that of `steps` (0: run to `steps`). A later --resume continues the same schedule.
    stop_after: int = 0
    # How processes share the work: "ddp" replicates the model (fine while it fits one device);
    # "fsdp" shards parameters, gradients and optimizer state (FSDP2 fully_shard per backbone layer
    # and DiT block; the paper's 4B backbone needs it). FSDP runs are not resumable yet.
    strategy: str = "ddp"
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1 or self.diffusion_repeats < 1:
            raise ValueError("steps, batch_size and diffusion_repeats must be >= 1")
        if self.mixed_precision not in ("auto", "bf16", "off"):
            raise ValueError(f"mixed_precision must be auto, bf16 or off, got {self.mixed_precision!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be constant or cosine, got {self.lr_schedule!r}")
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.stop_after < 0:
            raise ValueError(f"stop_after must be >= 0, got {self.stop_after}")
        if self.state_noise < 0:
            raise ValueError(f"state_noise must be >= 0, got {self.state_noise}")
        if not 0.0 <= self.state_dropout < 1.0:
            raise ValueError(f"state_dropout must be in [0, 1), got {self.state_dropout}")
        if self.strategy not in ("ddp", "fsdp"):
            raise ValueError(f"strategy must be ddp or fsdp, got {self.strategy!r}")
        if self.object_loss_weight < 0:
            raise ValueError(f"object_loss_weight must be >= 0, got {self.object_loss_weight}")


@dataclass
class SFTResult:
    checkpoint: Path
    start_step: int
    end_step: int
    losses: list[float] = field(default_factory=list)  # global mean loss of each step run here


class StepBatchSampler(TorchSampler[list[int]]):
    """This rank's sample indices for steps start..end-1 (resumable mid-epoch, identical across world sizes)."""

    def __init__(self, num_samples: int, batch_size: int, info: DistInfo, seed: int, start: int, end: int) -> None:
        self.global_batch = batch_size * info.world_size
        self.steps_per_epoch = num_samples // self.global_batch
        if self.steps_per_epoch < 1:
            raise ValueError(
                f"the dataset has {num_samples} samples, fewer than one global batch of "
                f"{self.global_batch} ({batch_size} x {info.world_size} processes); lower --batch-size"
            )
        self.batch_size, self.info, self.start, self.end = batch_size, info, start, end
        self._sampler = DistributedSampler(
            range(num_samples), num_replicas=info.world_size, rank=info.rank, shuffle=True, seed=seed, drop_last=True
        )

    def __len__(self) -> int:
        return max(0, self.end - self.start)

    def __iter__(self) -> Iterator[list[int]]:
        epoch, indices = None, None
        for step in range(self.start, self.end):
            e, pos = divmod(step, self.steps_per_epoch)
            if e != epoch:
                self._sampler.set_epoch(e)
                epoch, indices = e, list(self._sampler)
            yield indices[pos * self.batch_size : (pos + 1) * self.batch_size]


def step_noise(
    seed: int, step: int, global_batch: int, repeats: int, chunk: int, action_dim: int, info: DistInfo
) -> tuple[torch.Tensor, torch.Tensor]:
    """eps (B_local, R, N, A) and tau (B_local, R) of this rank's share of the global batch."""
    g = torch.Generator().manual_seed(seed * 1_000_003 + step)
    eps = torch.randn((global_batch, repeats, chunk, action_dim), generator=g)
    tau = torch.rand((global_batch, repeats), generator=g)
    return eps[info.rank :: info.world_size], tau[info.rank :: info.world_size]


def _optimizer(policy: AtomVLAPolicy, cfg: SFTConfig, fused: bool = True) -> tuple[torch.optim.Optimizer, list[str]]:
    decay, no_decay, names = [], [], []
    for n, p in policy.named_parameters():
        if not p.requires_grad:
            continue
        names.append(n)
        (decay if p.ndim >= 2 and "position" not in n and "embed" not in n else no_decay).append(p)
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    # Order the names like the optimizer's flat parameter index (group by group).
    order = {id(p): n for n, p in policy.named_parameters()}
    names = [order[id(p)] for g in groups for p in g["params"]]
    # fused: one kernel for every tensor's update (4x faster than the per-tensor loop on a CPU for
    # the demo config; the same optimizer state); FSDP's sharded DTensors take the foreach kernels
    kind = {"fused": True} if fused else {"foreach": True}
    return torch.optim.AdamW(groups, lr=cfg.lr, betas=cfg.betas, **kind), names


def learning_rate(cfg: SFTConfig, step: int) -> float:
    """The lr of optimizer step `step` (0-based)."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "cosine":
        span = max(1, cfg.steps - cfg.warmup_steps)
        return cfg.lr * 0.5 * (1 + math.cos(math.pi * (step - cfg.warmup_steps) / span))
    return cfg.lr


def _use_bf16(cfg: SFTConfig, device: torch.device) -> bool:
    return cfg.mixed_precision == "bf16" or (cfg.mixed_precision == "auto" and device.type == "cuda")


def train_sft(
    policy_config: PolicyConfig,
    episodes: Sequence[Episode],
    out: str | Path,
    cfg: SFTConfig = SFTConfig(),
    *,
    resume: bool = False,
    overwrite: bool = False,
    provenance: dict | None = None,
) -> SFTResult:
    """Train (or resume, from `out`) and write the checkpoint to `out`. Run under torchrun for DDP."""
    out = Path(out)
    if not resume and not overwrite and is_policy_checkpoint(out):
        raise FileExistsError(
            f"{out} already holds a checkpoint; pass --resume to continue it, --overwrite to "
            "start over, or choose another --out"
        )
    if out.exists() and not is_policy_checkpoint(out) and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"--out {out} exists and is not a policy checkpoint; choose a new or empty directory")
    info = init_distributed(cfg.device)
    try:
        return _train(policy_config, episodes, out, cfg, resume, info, provenance)
    finally:
        if info.distributed:
            import torch.distributed as dist

            dist.destroy_process_group()


def _train(
    policy_config: PolicyConfig,
    episodes: Sequence[Episode],
    out: Path,
    cfg: SFTConfig,
    resume: bool,
    info: DistInfo,
    provenance: dict | None = None,
) -> SFTResult:
    from tqdm import tqdm

    device = info.device
    start = 0
    if resume:
        if not (out / TRAIN_STATE_DIR).is_dir():
            raise FileNotFoundError(
                f"--resume: {out} has no {TRAIN_STATE_DIR}/ (not a checkpoint written by train sft)"
            )
        saved = read_strategy(out / TRAIN_STATE_DIR)
        if (saved == "fsdp") != (cfg.strategy == "fsdp"):
            raise ValueError(
                f"--resume: {out} was saved by a --strategy {saved} run; resume it with --strategy {saved} "
                f"(not {cfg.strategy}): the optimizer state is {'sharded' if saved == 'fsdp' else 'one file'}"
            )
        policy = load_policy(out, device=device)
        policy.train()
    else:
        torch.manual_seed(cfg.seed)
    head = (policy.config if resume else policy_config).head
    bb = (policy.config if resume else policy_config).backbone
    has_probe = (policy.config if resume else policy_config).object_probe
    if has_probe != (cfg.object_loss_weight > 0):
        raise ValueError(
            "the policy config has an object probe but --object-loss is 0 (give its weight)"
            if has_probe
            else "--object-loss needs a policy config with object_probe (train sft --object-loss W sets it)"
        )
    mode = (policy.config if resume else policy_config).action_mode
    embodiment = (policy.config if resume else policy_config).embodiment
    other = sorted({ep.embodiment for ep in episodes} - {embodiment})
    if other:
        raise ValueError(
            f"the dataset's episodes are for {', '.join(other)}, the policy config for {embodiment}: "
            "choose the config of the dataset's embodiment (e.g. --config libero for LIBERO demos)"
        )
    dataset = EpisodeSampleDataset(episodes, head.chunk_size, bb.cameras, object_targets=has_probe, action_mode=mode)
    if not resume:
        normalizer = Normalizer.fit(
            *dataset.states_and_actions(), kind=policy_config.normalization, embodiment=policy_config.embodiment
        )
        with torch.device(device):
            policy = AtomVLAPolicy.build(policy_config, normalizer=normalizer)
        if cfg.init_from:
            _warm_start(policy, cfg.init_from)
        if policy.object_probe is not None and dataset.object_targets is not None:
            from atomvla_core.train.object_targets import target_statistics

            policy.object_probe.set_statistics(*map(torch.as_tensor, target_statistics(dataset.object_targets)))
        policy.train()
    if cfg.gradient_checkpointing and bb.trainable:
        policy.backbone.vlm.activation_checkpointing_enable({"use_reentrant": False})
    fsdp = cfg.strategy == "fsdp" and info.distributed
    if fsdp:  # shard first: the optimizer must see the sharded (DTensor) parameters
        model = wrap_fsdp(policy, info, bf16=_use_bf16(cfg, device))
    optimizer, names = _optimizer(policy, cfg, fused=not fsdp)
    if resume and cfg.strategy == "fsdp":
        state = load_sharded_state(out / TRAIN_STATE_DIR, policy, optimizer, names, info.world_size)
        start = int(state["step"])
        if state["resharded_from"]:
            log.info("re-sharded the saved state from %d to %d processes", state["resharded_from"], info.world_size)
    elif resume:
        state = load_train_state(out / TRAIN_STATE_DIR, optimizer, names)
        start = int(state["step"])
    if start >= cfg.steps:
        log.warning("checkpoint %s is already at step %d >= --steps %d; nothing to do", out, start, cfg.steps)
        return SFTResult(out, start, start)

    if not fsdp:
        model = wrap_ddp(policy, info)
    batches = StepBatchSampler(len(dataset), cfg.batch_size, info, cfg.seed, start, cfg.steps)
    loader = DataLoader(
        dataset,
        batch_sampler=batches,
        collate_fn=SampleCollator(policy.processor, policy.normalizer),
        num_workers=cfg.num_workers,
        # workers decode (--stream) and process the next batches while the model trains
        prefetch_factor=cfg.prefetch if cfg.num_workers else None,
        multiprocessing_context="spawn" if cfg.stream and cfg.num_workers else None,
        persistent_workers=False,
    )
    # Metrics go beside `out` until the first checkpoint exists, then into it (saves swap the directory).
    metrics_path = out / METRICS_FILE
    metrics = MetricsLog(metrics_path if resume else out.with_name(f".{out.name}.metrics.jsonl"), enabled=info.is_main)
    if resume:
        metrics.truncate_after(start)
    elif info.is_main:
        metrics.path.unlink(missing_ok=True)  # left by a run that died before its first save
    # FSDP casts through its MixedPrecisionPolicy instead of autocast
    use_autocast = _use_bf16(cfg, device) and not fsdp
    autocast = torch.autocast(device.type, dtype=torch.bfloat16) if use_autocast else nullcontext()
    include_backbone = bb.trainable or bb.weights_dir is None
    run_info = {"trainer": "sft", "sft_config": dataclasses.asdict(cfg), "world_size": info.world_size}

    sharded = cfg.strategy == "fsdp"  # also with one process: the same resumable format
    staging = out.with_name(f".{out.name}.shards")

    def save(step_done: int) -> None:
        full = full_state_dict(policy, info) if fsdp else None  # a collective: every rank takes part
        if sharded:  # every rank writes its own shards (collective), the main rank files them
            if info.is_main and staging.exists():
                shutil.rmtree(staging)  # left by a run that died mid-save
            barrier(info)
            groups = save_sharded_state(policy, optimizer, staging)
        if not info.is_main:
            return
        live = metrics.path

        def extra(tmp: Path) -> None:
            if sharded:
                finish_sharded_state(
                    staging, tmp / TRAIN_STATE_DIR, groups, names, step_done, info.world_size, run_info
                )
            else:
                save_train_state(tmp / TRAIN_STATE_DIR, optimizer, names, step_done, extra=run_info)
            if live.is_file():
                shutil.copyfile(live, tmp / METRICS_FILE)

        save_policy(
            policy,
            out,
            include_backbone=include_backbone,
            extra=extra,
            state_dict=full,
            metadata={"trained_steps": step_done, **({"training_data": provenance} if provenance else {})},
        )
        if live != metrics_path:
            live.unlink(missing_ok=True)
            metrics.path = metrics_path

    params = [p for p in policy.parameters() if p.requires_grad]
    losses: list[float] = []
    bar = tqdm(
        total=cfg.steps,
        initial=start,
        desc="sft",
        unit="step",
        disable=not (cfg.progress and info.is_main),
        dynamic_ncols=True,
    )
    t_last = time.perf_counter()
    step = start
    end = min(cfg.steps, cfg.stop_after) if cfg.stop_after else cfg.steps
    for step, batch in zip(
        range(start, end), loader, strict=False
    ):  # strict=False: the loader covers start..steps; --stop-after ends earlier on purpose
        batch = batch.to(device)
        lr = learning_rate(cfg, step)
        for g in optimizer.param_groups:
            g["lr"] = lr
        noise, tau = step_noise(
            cfg.seed, step, batches.global_batch, cfg.diffusion_repeats, head.chunk_size, head.action_dim, info
        )
        state = batch.state
        if (
            cfg.state_noise > 0 or cfg.state_dropout > 0
        ):  # seeded per step like the flow noise: resumable, world-size independent
            g = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step + 7_919)
            jitter = torch.randn((batches.global_batch, state.shape[1]), generator=g)[info.rank :: info.world_size]
            keep = (torch.rand(batches.global_batch, generator=g) >= cfg.state_dropout)[info.rank :: info.world_size]
            state = (state + cfg.state_noise * jitter.to(device)) * keep[:, None].to(device, state.dtype)
        object_loss = None
        with autocast:
            if has_probe:
                loss, object_loss = model(batch.inputs, state, batch.actions, noise, tau, batch.objects)
                total = loss + cfg.object_loss_weight * object_loss
            else:
                total = loss = model(batch.inputs, state, batch.actions, noise, tau)
        total.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else math.inf)
        if hasattr(grad_norm, "full_tensor"):  # FSDP: a DTensor
            grad_norm = grad_norm.full_tensor()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        mean_loss = float(all_reduce_mean(loss.detach().float(), info))
        # a collective: every rank takes part, not only the one that logs
        mean_object_loss = None if object_loss is None else float(all_reduce_mean(object_loss.detach().float(), info))
        if not math.isfinite(mean_loss):
            raise FloatingPointError(f"loss is {mean_loss} at step {step}; lower --lr or check the data")
        losses.append(mean_loss)
        bar.update(1)
        bar.set_postfix(
            loss=f"{mean_loss:.4f}", **({"objects": f"{mean_object_loss:.3f}"} if mean_object_loss is not None else {})
        )
        if info.is_main and ((step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps):
            now = time.perf_counter()
            metrics.log(
                {
                    "step": step + 1,
                    "loss": mean_loss,
                    "grad_norm": float(grad_norm),
                    **({"object_loss": mean_object_loss} if mean_object_loss is not None else {}),
                    "lr": lr,
                    "samples_per_s": batches.global_batch / max(now - t_last, 1e-9),
                    "epoch": step // batches.steps_per_epoch,
                    "time": time.time(),
                }
            )
        t_last = time.perf_counter()
        if cfg.save_every and (step + 1) % cfg.save_every == 0 and step + 1 < cfg.steps:
            save(step + 1)
            barrier(info)
    bar.close()
    save(end)
    barrier(info)
    return SFTResult(out, start, end, losses)


def _warm_start(policy: AtomVLAPolicy, checkpoint: str | Path) -> None:
    from safetensors.torch import load_file

    from atomvla_core.model.checkpoint import WEIGHTS_FILE

    path = Path(checkpoint) / WEIGHTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"--init {checkpoint}: no {WEIGHTS_FILE} (expected a policy checkpoint directory)")
    own = policy.state_dict()
    weights = load_file(str(path))
    bad = [k for k, v in weights.items() if k in own and own[k].shape != v.shape]
    unknown = [k for k in weights if k not in own]
    missing = [k for k in own if k not in weights]
    # the object probe is a training-only readout: a warm start may add a fresh one
    nonzero = [k for k in missing if not k.startswith("object_probe.") and torch.count_nonzero(own[k])]
    if bad or unknown or nonzero:
        raise ValueError(
            f"--init {checkpoint} does not fit this config: shape mismatch {bad[:5]}, unknown {unknown[:5]}, "
            f"missing non-zero-initialised {nonzero[:5]}"
        )
    policy.load_state_dict(weights, strict=False)
    log.info("warm start from %s (%d tensors; new, zero-initialised: %s)", checkpoint, len(weights), missing)
