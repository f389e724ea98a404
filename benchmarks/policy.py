"""Policy benchmark: SFT throughput, predict_chunk latency, and the 4B config's size.

    .venv/bin/python benchmarks/policy.py                       # tiny on CPU + 4B figures (meta device)
    .venv/bin/python benchmarks/policy.py --config qwen3vl-4b --device cuda --dtype bf16
                                                                # 4B latency on a GPU, random weights
    .venv/bin/python benchmarks/policy.py --quick               # smoke run: 3 repeats, 2 SFT steps, batch 2

Prints medians:
  - SFT steps/s and samples/s (batch 8, R = 4 repeated diffusion steps) against R = 1 (baseline);
    for configs other than tiny the backbone is frozen (bf16 if --dtype bf16) and the head trains;
  - predict_chunk latency p50 at K = 10 (baseline) and K = 4, with the ratio, and its parts:
    backbone encode alone and the K head steps alone;
  - parameters per module and weight/training memory of the 4B config (built on the meta device).
Random weights: latency does not depend on training. No downloads. Does not assert.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _median_s(fn, repeats: int, device: torch.device, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    _sync(device)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        _sync(device)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _observation(policy, seed: int = 0):
    rng = np.random.default_rng(seed)
    h, w = policy.config.backbone.image_size  # camera_node delivers images at the model resolution
    images = {c: rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for c in policy.config.backbone.cameras}
    from atomvla_core.robot.spec import home_position

    return images, home_position(), "put the red cube into the bowl", "Pick up the red cube"


def build(config_name: str, device: torch.device, dtype: torch.dtype):
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.policy import AtomVLAPolicy

    cfg = get_policy_config(config_name)
    if config_name != "tiny":
        cfg = cfg.replace(**{"backbone.trainable": False})
    torch.manual_seed(0)
    t = time.perf_counter()
    with torch.device(device):
        policy = AtomVLAPolicy.build(cfg)  # random init, directly on the device
    if dtype != torch.float32:
        if config_name == "tiny":
            policy.cast_parameters(dtype)
        else:  # frozen backbone in low precision, the trained head in fp32 (autocast runs it in bf16)
            for p in policy.backbone.parameters():
                p.data = p.data.to(dtype)
    _sync(device)
    print(
        f"built {config_name} on {device} ({dtype}) in {time.perf_counter() - t:.1f} s: "
        f"{sum(p.numel() for p in policy.parameters()):,} parameters"
    )
    return policy.eval()


def bench_sft(policy, device: torch.device, dtype: torch.dtype, steps: int, batch: int) -> None:
    from atomvla_core.train.samples import EpisodeSampleDataset, SampleCollator
    from atomvla_core.train.synthetic import synthetic_episodes

    cfg = policy.config
    eps = synthetic_episodes(2, length=max(batch, 8), image_hw=cfg.backbone.image_size, cameras=cfg.backbone.cameras)
    ds = EpisodeSampleDataset(eps, cfg.head.chunk_size, cfg.backbone.cameras)
    collate = SampleCollator(policy.processor, policy.normalizer)
    batch_data = collate([ds[i % len(ds)] for i in range(batch)]).to(device)
    params = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-4)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16, enabled=dtype == torch.bfloat16)
    policy.train()
    g = torch.Generator().manual_seed(0)
    rates = {}
    for repeats in (1, 4):
        noise = torch.randn((batch, repeats, cfg.head.chunk_size, cfg.head.action_dim), generator=g)
        tau = torch.rand((batch, repeats), generator=g)

        def step(noise=noise, tau=tau):  # this iteration's draws, bound now (B023)
            with autocast:
                loss = policy(batch_data.inputs, batch_data.state, batch_data.actions, noise, tau)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 1.0)
            opt.step()
            opt.zero_grad(set_to_none=True)

        rates[repeats] = _median_s(step, steps, device)
    policy.eval()
    frozen = "" if cfg.backbone.trainable else " (backbone frozen, head trained)"
    print(
        f"SFT step{frozen}, batch {batch}: R=1 {1 / rates[1]:.2f} steps/s (baseline), "
        f"R=4 {1 / rates[4]:.2f} steps/s = {batch / rates[4]:.1f} samples/s; R=4 costs {rates[4] / rates[1]:.2f}x R=1"
    )
    if device.type == "cuda":
        print(f"  peak GPU memory {torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB")


def bench_latency(policy, device: torch.device, repeats: int) -> None:
    images, state, instr, sub = _observation(policy)
    t10 = _median_s(lambda: policy.predict_chunk(images, state, instr, sub, num_steps=10, seed=0), repeats, device)
    t4 = _median_s(lambda: policy.predict_chunk(images, state, instr, sub, num_steps=4, seed=0), repeats, device)
    with torch.inference_mode():
        enc = _median_s(lambda: policy.encode_observations([images], state[None], [instr], [sub]), repeats, device)
        ctx = policy.encode_observations([images], state[None], [instr], [sub])
        head10 = _median_s(lambda: policy.sample(ctx, num_steps=10), repeats, device)
    n_tokens = int(ctx.mask.sum())
    print(f"predict_chunk p50: K=10 {t10 * 1e3:.1f} ms (baseline), K=4 {t4 * 1e3:.1f} ms, ratio K4/K10 {t4 / t10:.2f}")
    print(
        f"  parts: backbone encode {enc * 1e3:.1f} ms ({n_tokens} tokens), 10 head steps {head10 * 1e3:.1f} ms "
        f"({head10 / 10 * 1e3:.2f} ms/step)"
    )
    if device.type == "cuda":
        print(f"  peak GPU memory {torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB")


def report_4b() -> None:
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.info import format_bytes, memory_figures, meta_policy, parameter_table

    t = time.perf_counter()
    policy = meta_policy(get_policy_config("qwen3vl-4b"))
    print(f"qwen3vl-4b on the meta device (built in {time.perf_counter() - t:.2f} s):")
    for row in parameter_table(policy):
        if row.name in ("backbone", "backbone.visual", "backbone.language_model", "head", "total"):
            print(f"  {row.name:<26}{row.parameters:>16,} parameters  {format_bytes(2 * row.parameters):>11} in bf16")
    for k, v in memory_figures(policy).items():
        print(f"  {k:<26}{format_bytes(v):>16}")
    frozen = meta_policy(get_policy_config("qwen3vl-4b").replace(**{"backbone.trainable": False}))
    m = memory_figures(frozen)
    print(
        f"  frozen backbone: bf16 backbone {format_bytes(m['frozen_weights_bf16'])} + head AdamW state "
        f"{format_bytes(m['adamw_train_state_fp32'])} (before activations)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 timed calls, 2 SFT steps of batch 2")
    ap.add_argument("--config", default="tiny", help="tiny | qwen3vl-4b")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--dtype", default="fp32", choices=["fp32", "bf16"])
    ap.add_argument("--repeats", type=int, default=20, help="timed calls per figure")
    ap.add_argument("--sft-steps", type=int, default=10, help="timed SFT steps per figure (0: skip)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    ap.add_argument("--no-4b-report", action="store_true")
    args = ap.parse_args()
    if args.quick:
        args.repeats, args.batch = 3, 2
        args.sft_steps = min(args.sft_steps, 2)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    dtype = torch.bfloat16 if args.dtype == "bf16" else torch.float32
    dev_name = (
        torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    )
    print(f"benchmarks/policy.py: config {args.config}, {dev_name}, {args.dtype}, torch {torch.__version__}")
    policy = build(args.config, device, dtype)
    if args.sft_steps:
        bench_sft(policy, device, dtype, args.sft_steps, args.batch)
    bench_latency(policy, device, args.repeats)
    if not args.no_4b_report:
        report_4b()


if __name__ == "__main__":
    main()
