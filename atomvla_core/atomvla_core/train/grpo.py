"""Offline GRPO post-training of the action head (method.md, "GRPO post-training").

    states  : frames of the demonstrations (every `state_stride`-th); the frozen backbone runs once
              per state and its features H_t are cached (StateBank), so a step only runs the head
    sample  : K candidate chunks per state with the marginal-preserving Flow-SDE (grpo_sde.py),
              recording each denoising chain
    reward  : the world model's subgoal reward r = -(l_sub E_sub + l_goal E_goal + alpha D) per chunk
    update  : advantages normalised within each state's group of K; loss = -mean(A log pi) +
              lambda mean(KL(pi || pi_ref)), log pi = sum of the chain's Gaussian step log-densities,
              KL in closed form per step; pi_ref = a frozen copy of the SFT head. One optimizer step
              per sampled batch (on-policy), so log pi is evaluated at the sampling parameters.
Only head.* parameters are trained; the result is a normal policy checkpoint (model/checkpoint.py).
Under torchrun each process takes its share of every step's states (like SFT) and the head's
gradients are averaged by DDP.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from atomvla_core.data.episode import Episode
from atomvla_core.data.provenance import with_lineage
from atomvla_core.model.checkpoint import TRAIN_STATE_DIR, load_policy, read_checkpoint_config, save_policy
from atomvla_core.model.action_space import from_model_actions
from atomvla_core.model.policy import AtomVLAPolicy, PolicyContext
from atomvla_core.train.distributed import (
    DistInfo,
    all_reduce_mean,
    barrier,
    init_distributed,
    shutdown_distributed,
    wrap_ddp,
)
from atomvla_core.model.flow import time_grid
from atomvla_core.train.grpo_sde import (
    FlowSDESampler,
    chain_log_probs,
    gaussian_step_kl,
    group_advantages,
    grpo_loss,
    sde_mean,
)
from atomvla_core.train.metrics import METRICS_FILE, MetricsLog
from atomvla_core.train.train_state import load_train_state, save_train_state
from atomvla_core.world_model.reward import RewardWeights, StateTargets, SubgoalReward, state_targets

# (indices of the states in the bank (B,), chunks in robot units (B, K, N, 14)) -> {"reward": (B, K), ...}
RewardFn = Callable[[Sequence[int], torch.Tensor], dict[str, torch.Tensor]]


@dataclass(frozen=True)
class GRPOConfig:
    steps: int = 100
    states_per_step: int = 4  # per process; each state gets K candidates
    num_candidates: int = 10  # K
    noise_level: float = 0.7  # a of the Flow-SDE (Flow-GRPO's default)
    num_flow_steps: int | None = None  # None: the policy's flow.num_steps
    kl_weight: float = 0.01  # lambda
    lr: float = 1e-5
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    adv_eps: float = 1e-4
    state_stride: int = 1  # every n-th frame of each episode is a GRPO state
    reward: RewardWeights = field(default_factory=RewardWeights)
    log_every: int = 1
    save_every: int = 0  # steps between checkpoints with a resumable train state (0: at the end only)
    # V-JEPA2 encodings of the dataset's frames on disk (world_model/encoder.py LatentCache; the
    # same directory as `train world-model --cache-dir`): computed once, reused by every run;
    # another encoder or resolution has another fingerprint, so it is never reused wrongly
    latent_cache: str | None = None
    seed: int = 0
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.steps < 1 or self.states_per_step < 1 or self.state_stride < 1:
            raise ValueError("steps, states_per_step and state_stride must be >= 1")
        if self.num_candidates < 2:
            raise ValueError(
                f"GRPO needs >= 2 candidates per state to normalise within a group, got {self.num_candidates}"
            )
        if self.noise_level <= 0:
            raise ValueError(
                f"noise_level must be > 0 (0 is the ODE, which has no log-probabilities), got {self.noise_level}"
            )
        if self.kl_weight < 0 or self.lr <= 0:
            raise ValueError("kl_weight must be >= 0 and lr > 0")


@dataclass
class GRPOResult:
    checkpoint: Path | None
    history: list[dict[str, float]]


# ---- cached backbone features ---------------------------------------------------------------------
class StateBank:
    """The GRPO states: (episode, frame) ids and their cached PolicyContext (one row each, on CPU)."""

    def __init__(self) -> None:
        self.ids: list[tuple[int, int]] = []
        self._features: list[torch.Tensor] = []
        self._masks: list[torch.Tensor] = []
        self._states: list[torch.Tensor] = []
        self._objects: list[torch.Tensor] = []  # the probe's readout, for object-conditioned heads
        self._robot_states: list[torch.Tensor] = []  # s_t in robot units (delta-action policies)

    def __len__(self) -> int:
        return len(self.ids)

    @torch.no_grad()
    def add_episode(self, policy: AtomVLAPolicy, e: int, ep: Episode, stride: int, batch: int = 16) -> None:
        frames = list(range(0, len(ep), stride))
        cams = policy.config.backbone.cameras
        for s in range(0, len(frames), batch):
            ts = frames[s : s + batch]
            ctx = policy.encode_observations(
                [{c: ep.images[c][t] for c in cams} for t in ts],
                ep.state[ts],
                [ep.instruction] * len(ts),
                [ep.subtask_at(t) for t in ts],
            )
            for i, t in enumerate(ts):
                self.ids.append((e, t))
                self._features.append(ctx.features[i].cpu())
                self._masks.append(ctx.mask[i].cpu())
                self._states.append(ctx.state[i].cpu())
                if ctx.objects is not None:
                    self._objects.append(ctx.objects[i].cpu())
                self._robot_states.append(torch.as_tensor(ep.state[t], dtype=torch.float64))

    def states(self, idx: Sequence[int]) -> torch.Tensor:
        """(B, 14) robot-unit states of the given rows."""
        return torch.stack([self._robot_states[i] for i in idx])

    def context(self, idx: Sequence[int], device: torch.device | str) -> PolicyContext:
        """A padded batch: features (B, L, D) with mask False on the padding."""
        L = max(self._features[i].shape[0] for i in idx)
        D = self._features[idx[0]].shape[1]
        feats = torch.zeros((len(idx), L, D), dtype=self._features[idx[0]].dtype)
        mask = torch.zeros((len(idx), L), dtype=torch.bool)
        for j, i in enumerate(idx):
            n = self._features[i].shape[0]
            feats[j, :n] = self._features[i]
            mask[j, :n] = self._masks[i]
        state = torch.stack([self._states[i] for i in idx])
        objects = torch.stack([self._objects[i] for i in idx]).to(device) if self._objects else None
        return PolicyContext(feats.to(device), mask.to(device), state.to(device), objects)


TERMS = ("e_sub", "e_goal", "deviation")  # the reward's terms a reward function may report, logged


class WorldModelRewardFn:
    """The subgoal reward of the world model for the bank's states (targets precomputed per state)."""

    def __init__(self, world_model, targets: list[StateTargets], weights: RewardWeights) -> None:
        self.reward = SubgoalReward(world_model, weights)
        self.targets = targets

    def __call__(self, idx: Sequence[int], chunks: torch.Tensor) -> dict[str, torch.Tensor]:
        # One batched pass per state (its K candidates), not one over all states: the rewards then
        # do not depend on how many states a process holds (bit-identical under DDP and in one
        # process). Batching the states as well gains little (benchmarks/grpo.py).
        parts = [self.reward.score([self.targets[i]], chunks[j : j + 1]) for j, i in enumerate(idx)]
        cat = lambda name: torch.cat([getattr(p, name) for p in parts])  # noqa: E731
        return {"reward": cat("reward"), "e_sub": cat("e_sub"), "e_goal": cat("e_goal"), "deviation": cat("deviation")}


# ---- the objective (one module, so DDP sees one forward per backward) ------------------------------
def all_step_means(head: nn.Module, ctx: PolicyContext, chain: torch.Tensor, noise_level: float) -> torch.Tensor:
    """mu(x_k) of every denoising step of stored chains (B, K+1, N, A) in ONE head forward over
    B*K rows (the context projected once per state, then repeated): the same numbers as
    grpo_sde.chain_step_means, without K sequential passes. -> (B, K, N, A)."""
    B, K = chain.shape[0], chain.shape[1] - 1
    projected = head.project_context(ctx.features.to(head.context_proj.weight.dtype))
    # the per-state part (cross-attention keys/values, state embedding) once per state, shared by
    # its K steps: row b*K + k = state b, step k
    cache = head.cache(projected, ctx.mask, ctx.state, ctx.objects).repeat(K)
    taus = time_grid(K, device=chain.device)[:-1]
    x = chain[:, :-1].reshape(B * K, *chain.shape[2:])
    v = head.forward_cached(x, taus.repeat(B), cache).float()
    mu = sde_mean(x, v, taus.repeat(B).view(-1, *([1] * (x.ndim - 1))), 1.0 / K, noise_level)
    return mu.view(B, K, *chain.shape[2:])


class GRPOObjective(nn.Module):
    """head (trained) + ref_head (frozen SFT copy) -> loss of method.md on stored chains."""

    def __init__(self, head: nn.Module, noise_level: float, kl_weight: float) -> None:
        super().__init__()
        self.head = head
        self.ref_head = copy.deepcopy(head).requires_grad_(False).eval()
        self.noise_level = noise_level
        self.kl_weight = kl_weight

    def forward(
        self,
        features: torch.Tensor,
        mask: torch.Tensor,
        state: torch.Tensor,
        chain: torch.Tensor,
        advantages: torch.Tensor,
        objects: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, ...]:
        ctx = PolicyContext(features, mask, state, objects)
        means = all_step_means(self.head, ctx, chain, self.noise_level)
        with torch.no_grad():
            ref_means = all_step_means(self.ref_head, ctx, chain, self.noise_level)
        logp = chain_log_probs(means, chain, self.noise_level).sum(1)
        kl = gaussian_step_kl(means, ref_means, self.noise_level)
        loss, pg, kl_term = grpo_loss(logp, advantages, kl, self.kl_weight)
        return loss, pg.detach(), kl_term.detach(), logp.detach()


# ---- training -------------------------------------------------------------------------------------
def _step_draws(
    n_states: int, step: int, cfg: GRPOConfig, info: DistInfo, num_steps: int, chunk: tuple[int, int]
) -> tuple[list[int], torch.Tensor, torch.Tensor]:
    """This rank's share of step `step`'s global draw: state indices, the initial noise of their K
    candidates (B*K, N, A) and every SDE step's noise (num_steps, B*K, N, A). Drawn for the global
    batch and sliced, so a run does not depend on how many processes share it."""
    total = cfg.states_per_step * info.world_size
    picks = np.random.default_rng([cfg.seed, step]).choice(n_states, size=total, replace=n_states < total)
    g = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
    K = cfg.num_candidates
    noise = torch.randn((total, K, *chunk), generator=g)
    step_noise = torch.randn((num_steps, total, K, *chunk), generator=g)
    mine = slice(info.rank, None, info.world_size)
    return (
        [int(i) for i in picks[mine]],
        noise[mine].reshape(-1, *chunk),
        step_noise[:, mine].reshape(num_steps, -1, *chunk),
    )


def train_grpo(
    policy: AtomVLAPolicy,
    episodes: Iterable[Episode],
    cfg: GRPOConfig,
    out: str | Path | None = None,
    *,
    world_model=None,
    reward_fn: RewardFn | None = None,
    info: DistInfo | None = None,
    init_meta: dict | None = None,
    resume: bool = False,
) -> GRPOResult:
    """GRPO on `policy` (in place: only policy.head changes). Reward: `reward_fn` if given, else the
    world model's subgoal reward. Writes the checkpoint to `out` (rank 0) when given.

    `resume`: `policy` is still the SFT policy (pi_ref of the KL); the trained head, the optimizer
    and the step come from the checkpoint in `out` (its train_state/). Every step's draws are
    seeded by (seed, step), so an interrupted-and-resumed run equals an uninterrupted one."""
    from tqdm import tqdm

    info = info or init_distributed(cfg.device)
    device = info.device
    policy.to(device)
    policy.backbone.requires_grad_(False)
    policy.eval()
    K = cfg.num_candidates
    num_steps = cfg.num_flow_steps or policy.config.flow.num_steps
    if world_model is not None and world_model.horizon != policy.chunk_size:
        raise ValueError(
            f"the world model scores {world_model.horizon}-step chunks but the policy emits {policy.chunk_size}; "
            f"train the world model with --horizon {policy.chunk_size}"
        )
    if reward_fn is None and world_model is None:
        raise ValueError("give a world model (or a reward_fn)")

    # States: backbone features once per state; reward targets from the world model's latents.
    bank, targets = StateBank(), []
    cache = None
    if reward_fn is None:
        from atomvla_core.world_model.encoder import LatentCache

        world_model.to(device).eval()
        cache = LatentCache(world_model.encoder, cfg.latent_cache)
    ep_iter = episodes
    if cfg.progress and info.is_main:
        ep_iter = tqdm(episodes, desc="grpo: cache backbone features", unit="ep")
    for e, ep in enumerate(ep_iter):
        bank.add_episode(policy, e, ep, cfg.state_stride)
        if cache is not None:
            z = cache.get(ep)
            targets.extend(state_targets(ep, z, t, world_model.horizon) for t in range(0, len(ep), cfg.state_stride))
    if not len(bank):
        raise ValueError("no GRPO states: the dataset has no episodes")
    if reward_fn is None:
        reward_fn = WorldModelRewardFn(world_model, targets, cfg.reward)
    elif (states := getattr(reward_fn, "index", None)) is not None and list(states) != bank.ids:
        raise ValueError("the reward function's states are not the bank's (another dataset or --state-stride)")

    torch.manual_seed(cfg.seed)
    objective = GRPOObjective(policy.head, cfg.noise_level, cfg.kl_weight).to(device)  # ref = the SFT head
    named = [(n, p) for n, p in policy.head.named_parameters() if p.requires_grad]
    params, names = [p for _, p in named], [n for n, _ in named]
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    start = 0
    if resume:
        if out is None:
            raise ValueError("--resume needs --out: the checkpoint to continue")
        start = _resume_head(policy, optimizer, names, Path(out))
        if start >= cfg.steps:
            raise ValueError(f"--resume: {out} is already at step {start} >= --steps {cfg.steps}; raise --steps")
    model = wrap_ddp(objective, info)
    sampler = FlowSDESampler(cfg.noise_level)
    metrics = MetricsLog(Path(out or ".") / METRICS_FILE, enabled=info.is_main and out is not None)
    if resume:
        metrics.truncate_after(start)
    elif out is not None and info.is_main and (Path(out) / METRICS_FILE).is_file():
        (Path(out) / METRICS_FILE).unlink()
    history: list[dict[str, float]] = []
    bar = tqdm(
        range(start, cfg.steps),
        initial=start,
        total=cfg.steps,
        desc="grpo",
        unit="step",
        disable=not (cfg.progress and info.is_main),
        dynamic_ncols=True,
    )

    def save(step_done: int) -> Path | None:
        """(rank 0) the policy with the trained head + a resumable train state; the others wait."""
        ckpt = Path(out) if out is not None and info.is_main else None
        if ckpt is not None:
            inline = (init_meta or {}).get(
                "backbone_weights", "inline"
            ) == "inline" or policy.config.backbone.weights_dir is None
            scratch = ckpt.with_name(f".{ckpt.name}.metrics.jsonl")
            if (ckpt / METRICS_FILE).is_file():
                ckpt.parent.mkdir(parents=True, exist_ok=True)
                (ckpt / METRICS_FILE).replace(scratch)
            run_info = {"trainer": "grpo", "grpo_config": _jsonable(dataclasses.asdict(cfg))}

            def extra(tmp: Path) -> None:
                if scratch.is_file():
                    scratch.replace(tmp / METRICS_FILE)
                save_train_state(tmp / TRAIN_STATE_DIR, optimizer, names, step_done, extra=run_info)

            meta = {
                **run_info,
                "trained_steps": step_done,
                "world_size": info.world_size,
                **{
                    k: v
                    for k, v in (init_meta or {}).items()
                    if k.startswith("grpo_") and k not in ("grpo_training_data", "grpo_lineage")
                },
            }
            # the plans and wordings the policy was trained on carry over from its SFT ancestor
            # (the runtime planner and the policy's InstructionMap read them)
            ancestor = (init_meta or {}).get("training_data")
            kept = (
                {k: ancestor[k] for k in ("plans", "plan_instructions") if k in ancestor}
                if isinstance(ancestor, dict)
                else {}
            )
            # and what it and every ancestor trained on: the GRPO data, the SFT policy, the world model
            record = (init_meta or {}).get("grpo_training_data")
            if isinstance(record, dict):
                kept = {**record, **kept}
                for path, anc, role in (init_meta or {}).get("grpo_lineage", ()):
                    kept = with_lineage(kept, anc, path, role)
            if kept:
                meta["training_data"] = kept
            save_policy(policy, ckpt, include_backbone=inline, extra=extra, metadata=meta)
        if out is not None:
            barrier(info)
        return ckpt

    for step in bar:
        t0 = time.perf_counter()
        idx, noise, step_noise = _step_draws(
            len(bank), step, cfg, info, num_steps, (policy.chunk_size, policy.config.head.action_dim)
        )
        ctx = bank.context(idx, device).repeat(K)
        policy.head.eval()
        with torch.no_grad():
            res = sampler(policy.velocity_fn(ctx), noise.to(device), num_steps, step_noise=step_noise)
            chunks = policy.normalizer.unnormalize_action(res.actions.double())
            if policy.config.action_mode != "absolute":  # the reward compares robot-unit chunks
                state = bank.states(idx).to(chunks.device).double().repeat_interleave(K, dim=0)
                chunks = from_model_actions(chunks, state, policy.config.action_mode)
            chunks = chunks.float()
            terms = reward_fn(idx, chunks.view(len(idx), K, *chunks.shape[1:]))
        rewards = terms["reward"].to(device).float()
        adv = group_advantages(rewards, cfg.adv_eps)
        policy.head.train()
        loss, pg, kl, logp = model(ctx.features, ctx.mask, ctx.state, res.chain, adv.reshape(-1), ctx.objects)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else math.inf)
        optimizer.step()
        local = torch.stack(
            [
                loss.detach(),
                pg,
                kl,
                rewards.mean(),
                rewards.std(dim=1, unbiased=False).mean(),
                adv.abs().mean(),
                logp.mean(),
                (logp - res.log_probs.to(device)).abs().max(),
                *(terms[k].float().mean().to(device) for k in TERMS if k in terms),
                # each term's spread within a state's group: what its weight acts on in the advantages
                *(terms[k].float().std(dim=1, unbiased=False).mean().to(device) for k in TERMS if k in terms),
            ]
        ).float()
        vals = all_reduce_mean(local, info).tolist()
        keys = [
            "loss",
            "pg_loss",
            "kl",
            "reward_mean",
            "reward_group_std",
            "adv_abs_mean",
            "log_prob_mean",
            "log_prob_recompute_err",
        ]
        keys += [k for k in TERMS if k in terms] + [f"{k}_group_std" for k in TERMS if k in terms]
        rec = dict(zip(keys, vals, strict=True))
        rec.update(
            step=step + 1,
            grad_norm=float(grad_norm),
            lr=cfg.lr,
            candidates_per_s=len(idx) * K * info.world_size / max(time.perf_counter() - t0, 1e-9),
        )
        if not math.isfinite(rec["loss"]):
            raise FloatingPointError(f"GRPO loss is {rec['loss']} at step {step + 1}; lower --lr or --noise-level")
        history.append(rec)
        bar.set_postfix(r=f"{rec['reward_mean']:.3f}", kl=f"{rec['kl']:.3g}")
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            metrics.log(rec)
        if cfg.save_every and (step + 1) % cfg.save_every == 0 and step + 1 < cfg.steps:
            policy.eval()
            save(step + 1)
    bar.close()
    policy.eval()
    ckpt = save(cfg.steps)  # only rank 0 writes (and reports) the checkpoint
    return GRPOResult(ckpt, history)


def _resume_head(policy: AtomVLAPolicy, optimizer: torch.optim.Optimizer, names: list[str], out: Path) -> int:
    """Load the trained head and the optimizer state of the GRPO checkpoint in `out`; its step."""
    from safetensors.torch import load_file

    from atomvla_core.model.checkpoint import WEIGHTS_FILE

    state_dir = out / TRAIN_STATE_DIR
    if not state_dir.is_dir():
        raise FileNotFoundError(
            f"--resume: {out} has no {TRAIN_STATE_DIR}/ (not a GRPO checkpoint saved with a train state; "
            "runs saved before --resume existed cannot be continued)"
        )
    weights = load_file(str(out / WEIGHTS_FILE))
    head = {k.removeprefix("head."): v for k, v in weights.items() if k.startswith("head.")}
    policy.head.load_state_dict(head)  # strict: a head of another config is an error naming the keys
    state = load_train_state(state_dir, optimizer, names)
    if state.get("trainer") != "grpo":
        raise ValueError(f"--resume: {out} was written by `train {state.get('trainer', '?')}`, not `train grpo`")
    return int(state["step"])


def _jsonable(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    return d


def wm_training_data(path: str | Path) -> dict | None:
    """The world model's record of its data (config.json "train"."training_data"), if it has one."""
    import json

    try:
        doc = json.loads((Path(path) / "config.json").read_text())
    except (OSError, ValueError):
        return None
    rec = doc.get("train", {}).get("training_data") if isinstance(doc, dict) else None
    return rec if isinstance(rec, dict) else None


REWARDS = ("world-model", "sim")


def run_grpo_training(
    init: str | Path,
    world_model: str | Path | None,
    out: str | Path,
    steps: int,
    dataset: str | Path | None = None,
    synthetic: bool = False,
    synthetic_episodes: int = 8,
    resume: bool = False,
    reward: str = "world-model",
    **overrides: Any,
) -> GRPOResult:
    """The CLI's entry point (works under torchrun): load SFT policy + world model, train, save.
    reward "sim": the candidates are executed in MuJoCo instead (train/sim_reward.py; no world model)."""
    from atomvla_core.world_model.model import LatentWorldModel

    if (dataset is None) == (not synthetic):
        raise ValueError("give exactly one of --dataset DATASET or --synthetic")
    if reward not in REWARDS:
        raise ValueError(f"--reward {reward!r}: choose one of {list(REWARDS)}")
    if reward == "sim" and (synthetic or world_model is not None):
        raise ValueError("--reward sim replays sim demos: give --dataset, and no --world-model")
    if reward == "world-model" and world_model is None:
        raise ValueError("--reward world-model needs --world-model (atomvla train world-model), or use --reward sim")
    reward_keys = {"lambda_sub", "lambda_goal", "alpha"}
    weights = RewardWeights(
        **{k: overrides.pop(k) for k in list(overrides) if k in reward_keys and overrides[k] is not None}
    )
    cfg = GRPOConfig(steps=steps, reward=weights, **{k: v for k, v in overrides.items() if v is not None})
    info = init_distributed(cfg.device)
    try:
        _, meta = read_checkpoint_config(init)
        policy = load_policy(init, device=info.device)
        wm = LatentWorldModel.load(world_model, map_location=info.device) if world_model is not None else None
        if synthetic:
            from atomvla_core.world_model.synthetic import synthetic_episodes as make

            h, _ = policy.config.backbone.image_size
            assert wm is not None
            episodes: Iterable[Episode] = make(
                synthetic_episodes, seed=cfg.seed + 1000, image_size=max(h, wm.encoder.crop_size)
            )
        else:
            from atomvla_core.train.world_model import open_dataset

            episodes = open_dataset(dataset)
        from atomvla_core.data.lerobot import dataset_training_data

        lineage = [(str(init), meta.get("training_data"), "grpo --init")]
        if world_model is not None:
            lineage.append((str(world_model), wm_training_data(world_model), "grpo --world-model"))
        meta = dict(
            meta,
            grpo_init=str(init),
            grpo_world_model=str(world_model) if world_model is not None else None,
            grpo_reward=reward,
            grpo_training_data=({"sources": ["synthetic"]} if synthetic else dataset_training_data(dataset)),
            grpo_lineage=lineage,
        )
        reward_fn = None
        if reward == "sim":
            from atomvla_core.data.lerobot import read_dataset
            from atomvla_core.train.sim_reward import SimRewardFn

            reward_fn = SimRewardFn(
                read_dataset(dataset, load_images=False),
                cfg.state_stride,
                policy.chunk_size,
                cfg.reward,
                progress=cfg.progress and info.is_main,
            )
        if resume:  # the same pi_ref and world model as the run being continued
            if not (Path(out) / "config.json").is_file():
                raise FileNotFoundError(f"--resume: {out} holds no checkpoint to continue; drop --resume to start")
            _, saved = read_checkpoint_config(out)
            if saved.get("grpo_reward", "world-model") != reward:
                raise ValueError(f"--resume: {out} was trained with --reward {saved.get('grpo_reward')}, not {reward}")
            for key, now in (("grpo_init", init), ("grpo_world_model", world_model)):
                if saved.get(key) and now is not None and Path(saved[key]).resolve() != Path(now).resolve():
                    raise ValueError(
                        f"--resume: {out} was trained with --{key[5:].replace('_', '-')} {saved[key]}, not {now}"
                    )
        return train_grpo(
            policy, episodes, cfg, out, world_model=wm, reward_fn=reward_fn, info=info, init_meta=meta, resume=resume
        )
    finally:
        if info.distributed:
            shutdown_distributed()
