"""Stage II benchmark (tiny configs, CPU by default): world-model scoring and GRPO throughput.

    .venv/bin/python benchmarks/grpo.py [--quick] [--device cpu|cuda] [--world-model tiny|vitl-256]

Prints medians:
  - candidates scored per second by the subgoal reward, the K candidates of a state in one
    batched predictor pass vs one candidate per call (the baseline), and the ratio;
  - world-model latency: predictor rollout for 1 and for K candidates, encoder per frame;
  - GRPO: candidates and states per second of full steps (SDE sampling + reward + update);
  - the on-disk latent cache (--latent-cache / world model --cache-dir): encoding every frame of
    the episodes cold (V-JEPA2 forward + write) vs reading them back, and a whole GRPO run (setup +
    steps) with a warm cache against the same run encoding the frames itself (the baseline).
Random weights (latency does not depend on training). Does not assert.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _median_s(fn, repeats: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 repeats, K=4, 3 GRPO steps of 2 states")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--world-model", default="tiny")
    ap.add_argument("--candidates", type=int, default=None, help="K (default 10, --quick 4)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    reps = 3 if args.quick else 20
    dev = torch.device(args.device)
    torch.manual_seed(0)

    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.normalization import Normalizer
    from atomvla_core.model.policy import AtomVLAPolicy
    from atomvla_core.train.grpo import GRPOConfig, train_grpo
    from atomvla_core.world_model import (
        JointNormalization,
        LatentWorldModel,
        SubgoalReward,
        get_world_model_config,
        state_targets,
    )
    from atomvla_core.world_model.synthetic import synthetic_episodes

    K = args.candidates or (4 if args.quick else 10)
    eps = synthetic_episodes(2, seed=0, frames=20)
    states = np.concatenate([e.state for e in eps])
    actions = np.concatenate([e.action for e in eps])
    wm_cfg = get_world_model_config(args.world_model)
    wm = LatentWorldModel(wm_cfg, JointNormalization.fit(states, actions)).to(dev).eval()
    enc = wm.encoder
    print(
        f"device {dev}, world model {wm_cfg.name}: {enc.tokens_per_frame} tokens x {enc.latent_dim}, "
        f"predictor {wm_cfg.predictor.depth}x{wm_cfg.predictor.width}, {wm_cfg.predictor.num_blocks} blocks, "
        f"torch threads {torch.get_num_threads()}"
    )

    # -- encoder
    frame = eps[0].images["head"][:1]
    t_enc = _median_s(lambda: enc.encode_images(frame), reps)
    batch = eps[0].images["head"][:16]
    t_enc16 = _median_s(lambda: enc.encode_images(batch), reps) / 16
    print(f"encoder   1 frame {t_enc * 1e3:8.2f} ms   batched x16 {t_enc16 * 1e3:8.2f} ms/frame")

    # -- predictor latency
    z = enc.encode_episode(eps[0])
    tg = state_targets(eps[0], z, 3, wm.horizon)
    noise = torch.randn(K, wm.horizon, 14) * torch.as_tensor(wm.norm.std, dtype=torch.float32)
    cands = (tg.expert[None] + noise).float()
    with torch.no_grad():
        t1 = _median_s(lambda: wm.predict_end(tg.z_t, tg.state, cands[:1]), reps)
        tk = _median_s(lambda: wm.predict_end(tg.z_t, tg.state, cands), reps)
    print(f"predictor rollout 1 candidate {t1 * 1e3:8.2f} ms   {K} candidates {tk * 1e3:8.2f} ms")

    # -- scoring: batched vs one at a time
    reward = SubgoalReward(wm)
    t_batched = _median_s(lambda: reward.score([tg], cands[None]), reps)
    t_single = _median_s(lambda: [reward.score([tg], cands[k : k + 1][None]) for k in range(K)], reps)
    rb, rs = K / t_batched, K / t_single
    print(f"scoring   batched K={K}: {rb:9.0f} cand/s   one at a time: {rs:9.0f} cand/s   ratio {rb / rs:5.1f}x")
    B = 8
    t_states = _median_s(lambda: reward.score([tg] * B, cands[None].expand(B, -1, -1, -1)), reps)
    print(f"scoring   {B} states x K={K} in one pass: {B * K / t_states:9.0f} cand/s")

    # -- GRPO throughput with the tiny policy
    pcfg = get_policy_config("tiny")
    policy = AtomVLAPolicy.build(pcfg, normalizer=Normalizer.fit(states, actions)).to(dev)
    steps = 3 if args.quick else 10
    cfg = GRPOConfig(
        steps=steps,
        states_per_step=2 if args.quick else 4,
        num_candidates=K,
        lr=1e-4,
        state_stride=2,
        progress=False,
        device=args.device,
    )
    t = time.perf_counter()
    res = train_grpo(policy, eps, cfg, None, world_model=wm)
    total = time.perf_counter() - t
    rates = [h["candidates_per_s"] for h in res.history[1:]]
    cps = statistics.median(rates)
    print(
        f"grpo      {cfg.states_per_step} states x K={K} per step, {pcfg.flow.num_steps} SDE steps: "
        f"{cps:8.1f} cand/s = {cps / K:6.2f} states/s (median of {len(rates)} steps; "
        f"{total:.1f} s total incl. caching {len(eps)} episodes' backbone features)"
    )

    # -- latent cache: encode once, read back
    import tempfile

    from atomvla_core.world_model.encoder import LatentCache

    with tempfile.TemporaryDirectory() as tmp:
        frames = sum(len(e) for e in eps)
        t = time.perf_counter()
        LatentCache(enc, tmp).get_all(eps, progress=False)
        cold = time.perf_counter() - t
        warm = _median_s(lambda: LatentCache(enc, tmp).get_all(eps, progress=False), max(3, reps // 4), warmup=0)
        print(
            f"latents   {frames} frames: encode + write {cold * 1e3:8.1f} ms, read back {warm * 1e3:8.1f} ms "
            f"({cold / warm:5.1f}x)"
        )
        runs = {}
        for name, cache in (("encoding", None), ("warm cache", tmp)):
            c = GRPOConfig(**{**cfg.__dict__, "latent_cache": cache})
            pol = AtomVLAPolicy.build(pcfg, normalizer=Normalizer.fit(states, actions)).to(dev)
            t = time.perf_counter()
            train_grpo(pol, eps, c, None, world_model=wm)
            runs[name] = time.perf_counter() - t
        print(
            f"grpo run  {steps} steps: {runs['encoding']:.2f} s encoding the frames, {runs['warm cache']:.2f} s "
            f"with the warm cache ({runs['encoding'] / runs['warm cache']:.2f}x)"
        )


if __name__ == "__main__":
    main()
