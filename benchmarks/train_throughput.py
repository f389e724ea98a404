"""SFT, world-model and GRPO training throughput of the `demo` config on this machine's CPU cores,
before and after issue 25's changes, on the same data in one run: samples (or candidates) per
second and where a step's time goes (data, forward, backward, optimizer).

    .venv/bin/python benchmarks/train_throughput.py [--quick] [--episodes 6] [--steps 6] [--threads 0]

Data: scripted-expert demos collected here (seeds 0.., head camera as the demo checkpoint trains on),
exported to LeRobot v3. Rows:
  load       the dataset decoded and resized up front (what every `train sft` run did) against the
             frame cache (train/datasets.py: decoded once per dataset, then memory-mapped)
  sft        the demo config, batch --batch, R=4 repeated diffusion steps:
               before: the head recomputed the context's cross-attention keys/values for each of
                       the R draws, per-tensor AdamW, transformers' per-image vision attention and
                       Conv3d patch embedding, torch's default threads
               after:  keys/values once per sample, the R draws' queries folded into one
                       cross-attention call per sample, fused AdamW, the vision tower's batched
                       attention and linear patch embedding (model/vision_fast_paths.py); at 1
                       and at `cores` threads
  world model  tiny config, batch 64: per-tensor vs fused AdamW
  grpo       candidates/s of a step's SDE sampling (K=10, 10 denoising steps): the head
             recomputing the keys/values at every step against computing them once per state
Medians over --steps measured steps (after warm-up). No training runs beside it unless said.
Prints, does not assert.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def _median(fn, steps: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(steps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _dataset(root: Path, episodes: int) -> Path:
    from atomvla_core.data.export import export_dataset
    from atomvla_core.data.extract import ExtractionConfig
    from atomvla_core.data.lerobot import VideoConfig
    from atomvla_core.sim.collect import CollectConfig, collect_demos

    cfg = CollectConfig(cameras=("head",))  # what the demo config reads
    collect_demos("cube_to_bowl", episodes, root / "demos", seed=0, config=cfg, progress=False)
    export_dataset(
        root / "demos", root / "ds", ExtractionConfig(fps=15.0, cameras=("head",)), VideoConfig(), progress=False
    )
    return root / "ds"


def _old_loss(policy, inputs, state, actions, noise, tau):
    """The SFT loss as it was computed before: context repeated R times into the head."""
    from atomvla_core.model.backbone import MODEL_INPUT_KEYS
    from atomvla_core.model.flow import flow_matching_loss, interpolate

    B, R = tau.shape
    out = policy.backbone({k: inputs[k] for k in MODEL_INPUT_KEYS})
    ctx = policy.head.project_context(out.features).repeat_interleave(R, dim=0)
    mask = out.mask.repeat_interleave(R, dim=0)
    s = state.repeat_interleave(R, dim=0)
    a = actions.repeat_interleave(R, dim=0)
    eps = noise.reshape(B * R, *noise.shape[2:])
    t = tau.reshape(B * R)
    v = policy.head(interpolate(a, eps, t), t, s, ctx, mask)
    return flow_matching_loss(v, a, eps)


def bench_sft(episodes, batch: int, steps: int, cores: int, default_threads: int) -> None:
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.normalization import Normalizer
    from atomvla_core.model.policy import AtomVLAPolicy
    from atomvla_core.train.samples import EpisodeSampleDataset, SampleCollator
    from atomvla_core.train.sft import SFTConfig, _optimizer

    pc = get_policy_config("demo")
    ds = EpisodeSampleDataset(episodes, pc.head.chunk_size, pc.backbone.cameras)
    torch.manual_seed(0)
    policy = AtomVLAPolicy.build(pc, normalizer=Normalizer.fit(*ds.states_and_actions()))
    policy.train()
    collate = SampleCollator(policy.processor, policy.normalizer)
    rng = np.random.default_rng(0)
    R = 4

    def draw():
        b = collate([ds[int(i)] for i in rng.integers(0, len(ds), batch)])
        noise = torch.randn(batch, R, pc.head.chunk_size, pc.head.action_dim)
        return b, noise, torch.rand(batch, R)

    from atomvla_core.model import vision_fast_paths

    def threads(n: int) -> str:
        return f"{n} thread" + ("s" if n != 1 else "")

    configs = [(f"before ({threads(default_threads)})", default_threads, True)]
    configs += [(f"after, {threads(n)}", n, False) for n in dict.fromkeys((default_threads, 1, cores))]
    opts = [
        torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4)
        if old
        else _optimizer(policy, SFTConfig(), fused=True)[0]
        for _, _, old in configs
    ]
    parts = [{"data": [], "forward": [], "backward": [], "optimizer": []} for _ in configs]
    # the rows take turns step by step, so a shared machine's drift falls on all of them alike
    for k in range(steps + 1):
        for (_, n_threads, old), opt, part in zip(configs, opts, parts, strict=True):
            torch.set_num_threads(n_threads)
            # before: transformers' own vision attention (one call per image) and Conv3d patch embedding
            (vision_fast_paths.uninstall if old else vision_fast_paths.install)(policy.backbone.vlm)
            t0 = time.perf_counter()
            b, noise, tau = draw()
            t1 = time.perf_counter()
            loss = (
                _old_loss(policy, b.inputs, b.state, b.actions, noise, tau)
                if old
                else policy(b.inputs, b.state, b.actions, noise, tau)
            )
            t2 = time.perf_counter()
            loss.backward()
            t3 = time.perf_counter()
            opt.step()
            opt.zero_grad(set_to_none=True)
            t4 = time.perf_counter()
            if k:  # the first round warms up
                for key, dt in zip(part, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                    part[key].append(dt)
    vision_fast_paths.install(policy.backbone.vlm)
    torch.set_num_threads(default_threads)
    rows = []
    for (name, _, _), part in zip(configs, parts, strict=True):
        med = {k: statistics.median(v) for k, v in part.items()}
        total = sum(med.values())
        rows.append((name, batch / total, med, total))
    # the ratio of each round's step times too: robust to drift that is slower than a round
    rounds = [sum(p[key][i] for key in p) for p in parts for i in range(steps)]
    per_round = [
        statistics.median(rounds[i] / rounds[j * steps + i] for i in range(steps)) for j in range(len(configs))
    ]
    base = rows[0][1]
    print(
        f"sft  demo config, batch {batch}, R={R}, rows in turn: samples/s (ratio to before; median ratio of a "
        "round's steps)   data / forward / backward / optimizer ms"
    )
    for (name, rate, med, total), r in zip(rows, per_round, strict=True):
        split = " / ".join(f"{1e3 * med[k]:7.1f}" for k in ("data", "forward", "backward", "optimizer"))
        print(
            f"     {name:<26} {rate:6.2f} samples/s ({rate / base:4.2f}x; {r:4.2f}x)   {split}   "
            f"({1e3 * total:.0f} ms/step)"
        )


def bench_world_model(steps: int, default_threads: int) -> None:
    from atomvla_core.train.world_model import all_states, make_batch, world_model_losses
    from atomvla_core.world_model import JointNormalization, LatentWorldModel, get_world_model_config
    from atomvla_core.world_model.synthetic import synthetic_episodes

    torch.set_num_threads(default_threads)
    cfg = get_world_model_config("tiny")
    eps = synthetic_episodes(8, seed=0, frames=20, cameras=cfg.encoder.cameras)
    norm = JointNormalization.fit(np.concatenate([e.state for e in eps]), np.concatenate([e.action for e in eps]))
    wm = LatentWorldModel(cfg, norm)
    lat = [wm.encoder.encode_episode(e) for e in eps]
    index = all_states(eps)
    rng = np.random.default_rng(0)
    out = []
    for name, kw in (("per-tensor AdamW (before)", {}), ("fused AdamW (after)", {"fused": True})):
        opt = torch.optim.AdamW(wm.predictor.parameters(), lr=1e-3, **kw)

        def step(opt=opt) -> None:
            batch = make_batch(eps, lat, [index[i] for i in rng.integers(0, len(index), 64)], cfg.predictor)
            losses = world_model_losses(wm, batch)
            loss = losses.teacher_forcing + losses.rollout
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        out.append((name, 64 / _median(step, steps)))
    print(
        f"wm   tiny config, batch 64: {out[0][0]} {out[0][1]:.0f} samples/s, {out[1][0]} {out[1][1]:.0f} samples/s "
        f"({out[1][1] / out[0][1]:.2f}x)"
    )


def bench_grpo(episodes, steps: int, default_threads: int) -> None:
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.normalization import Normalizer
    from atomvla_core.model.policy import AtomVLAPolicy
    from atomvla_core.train.grpo_sde import FlowSDESampler

    torch.set_num_threads(default_threads)
    pc = get_policy_config("demo")
    torch.manual_seed(0)
    ep = episodes[0]
    policy = AtomVLAPolicy.build(pc, normalizer=Normalizer.fit(ep.state, ep.action)).eval()
    K, states = 10, 2
    with torch.no_grad():
        ctx = policy.encode_observations(
            [{c: ep.images[c][t] for c in pc.backbone.cameras} for t in range(states)],
            ep.state[:states],
            [ep.instruction] * states,
            [ep.subtask_at(t) for t in range(states)],
        ).repeat(K)
        projected = policy.head.project_context(ctx.features)
        before = lambda x, tau: policy.head(x, tau, ctx.state, projected, ctx.mask)  # noqa: E731
        sampler = FlowSDESampler(0.7)
        noise = torch.randn(states * K, pc.head.chunk_size, pc.head.action_dim)
        t_before = _median(lambda: sampler(before, noise, 10), steps)
        t_after = _median(lambda: sampler(policy.velocity_fn(ctx), noise, 10), steps)
    n = states * K
    print(
        f"grpo demo config, {states} states x K={K}, 10 SDE steps: keys/values every step (before) {n / t_before:.0f} "
        f"cand/s, once per state (after) {n / t_after:.0f} cand/s ({t_before / t_after:.2f}x)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 demo, batch 4, 1 measured step")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--batch", type=int, default=16, help="per process (scripts/train_demo_checkpoint.sh: 16 x 2)")
    ap.add_argument("--steps", type=int, default=12)
    a = ap.parse_args()
    if a.quick:
        a.episodes, a.batch, a.steps = 1, 4, 1
    os.environ.setdefault("MUJOCO_GL", "egl")
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.train.datasets import load_dataset_episodes

    cores = os.cpu_count() or 1
    default_threads = torch.get_num_threads()
    print(
        f"train throughput: {cores} CPUs, torch default threads {default_threads}; no training ran beside it unless said"
    )
    pc = get_policy_config("demo")
    with tempfile.TemporaryDirectory(prefix="atomvla_bench_train_") as tmp:
        os.environ["ATOMVLA_CACHE"] = str(Path(tmp) / "cache")
        ds = _dataset(Path(tmp), a.episodes)
        t = time.perf_counter()
        load_dataset_episodes(ds, pc.backbone.cameras, image_size=pc.backbone.image_size, progress=False, cache=False)
        t_decode = time.perf_counter() - t
        load_dataset_episodes(ds, pc.backbone.cameras, image_size=pc.backbone.image_size, progress=False)  # fills it
        t = time.perf_counter()
        episodes = load_dataset_episodes(ds, pc.backbone.cameras, image_size=pc.backbone.image_size, progress=False)
        t_cache = time.perf_counter() - t
        frames = sum(len(e) for e in episodes)
        print(
            f"load {a.episodes} demos ({frames} frames): decode + resize {t_decode:.2f} s (before), frame cache "
            f"{t_cache:.3f} s (after, {t_decode / max(t_cache, 1e-9):.0f}x)"
        )
        bench_sft(episodes, a.batch, a.steps, cores, default_threads)
        bench_world_model(a.steps, default_threads)
        bench_grpo(episodes, a.steps, default_threads)


if __name__ == "__main__":
    main()
