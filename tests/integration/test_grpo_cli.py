"""`atomvla train world-model` and `atomvla train grpo` as a user runs them, including torchrun
DDP (2 gloo processes on loopback train what one process does with the same global batch)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from atomvla_core.model.checkpoint import load_policy, save_policy
from atomvla_core.model.config import get_policy_config
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.policy import AtomVLAPolicy
from atomvla_core.train.grpo import run_grpo_training
from atomvla_core.train.metrics import read_metrics
from atomvla_core.world_model.model import LatentWorldModel
from atomvla_core.world_model.synthetic import synthetic_episodes

pytestmark = pytest.mark.slow
ENV = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo", PYTHONUNBUFFERED="1")
GRPO_ARGS = [
    "--synthetic",
    "--episodes",
    "2",
    "--steps",
    "2",
    "--state-stride",
    "8",
    "--candidates",
    "4",
    "--flow-steps",
    "4",
    "--lr",
    "1e-3",
    "--device",
    "cpu",
    "--seed",
    "0",
]


def _atomvla(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "atomvla_core.cli", *args], env=ENV, capture_output=True, text=True, timeout=timeout
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory):
    root = tmp_path_factory.mktemp("stage2")
    proc = _atomvla(
        "train",
        "world-model",
        "--config",
        "tiny",
        "--synthetic",
        "--episodes",
        "4",
        "--steps",
        "3",
        "--out",
        str(root / "wm"),
        "--device",
        "cpu",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ranking accuracy" in proc.stdout
    eps = synthetic_episodes(2, seed=1000, frames=12)
    torch.manual_seed(0)
    policy = AtomVLAPolicy.build(
        get_policy_config("tiny"),
        normalizer=Normalizer.fit(np.concatenate([e.state for e in eps]), np.concatenate([e.action for e in eps])),
    )
    save_policy(policy, root / "sft")
    return root


def test_user_errors_are_one_line(ckpts):
    wm = LatentWorldModel.load(ckpts / "wm")
    LatentWorldModel(wm.config.with_overrides(horizon=4), wm.norm, encoder=wm.encoder).save(ckpts / "wm4")
    proc = _atomvla(
        "train",
        "grpo",
        "--init",
        str(ckpts / "sft"),
        "--world-model",
        str(ckpts / "wm4"),
        "--out",
        str(ckpts / "bad"),
        *GRPO_ARGS,
    )
    assert proc.returncode == 2 and "train the world model with --horizon 10" in proc.stderr
    assert "Traceback" not in proc.stderr and not (ckpts / "bad").exists()
    # the other mistakes, in process (the CLI turns these ValueErrors into the same one-line errors)
    with pytest.raises(ValueError, match="--dataset DATASET or --synthetic"):
        run_grpo_training(ckpts / "sft", ckpts / "wm", ckpts / "bad", steps=1)
    with pytest.raises(ValueError, match="atomvla-policy"):
        run_grpo_training(ckpts / "wm", ckpts / "wm", ckpts / "bad", steps=1, synthetic=True)
    with pytest.raises(ValueError, match="is this a policy checkpoint"):
        run_grpo_training(ckpts / "sft", ckpts / "sft", ckpts / "bad", steps=1, synthetic=True)


def test_two_gloo_processes_match_one_process(ckpts):
    out2 = ckpts / "ddp2"
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes",
        "1",
        "--nproc_per_node",
        "2",
        "--master_addr",
        "127.0.0.1",
        "--master_port",
        str(_free_port()),
        "-m",
        "atomvla_core.cli",
        "train",
        "grpo",
        "--init",
        str(ckpts / "sft"),
        "--world-model",
        str(ckpts / "wm"),
        "--out",
        str(out2),
        "--states-per-step",
        "1",
        *GRPO_ARGS,
    ]
    proc = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.count("grpo -> ") == 1 and "mean reward" in proc.stdout  # only rank 0 reports
    assert load_policy(out2).chunk_size == 10  # a normal policy checkpoint

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        run_grpo_training(
            ckpts / "sft",
            ckpts / "wm",
            ckpts / "one",
            steps=2,
            synthetic=True,
            synthetic_episodes=2,
            state_stride=8,
            num_candidates=4,
            num_flow_steps=4,
            lr=1e-3,
            device="cpu",
            seed=0,
            states_per_step=2,
            progress=False,
        )
    finally:
        torch.set_num_threads(n)
    assert json.loads((out2 / "config.json").read_text())["world_size"] == 2
    # Step 1 is computed from the same states, noise and parameters: the global metrics agree, and
    # the DDP gradient norm is that of the whole batch (rank 1's half really contributed).
    r2, r1 = read_metrics(out2), read_metrics(ckpts / "one")
    for key in ("reward_mean", "reward_group_std", "loss", "grad_norm", "log_prob_mean"):
        np.testing.assert_allclose(r2[0][key], r1[0][key], rtol=1e-5, atol=1e-6, err_msg=key)
    np.testing.assert_allclose(r2[1]["reward_mean"], r1[1]["reward_mean"], rtol=1e-4)
    # Weights: Adam's first updates are ~lr * sign(g), so float-level gradient differences on the
    # few elements whose gradient is ~0 become lr-sized; every other element agrees.
    w2, w1, w0 = (load_file(str(p / "model.safetensors")) for p in (out2, ckpts / "one", ckpts / "sft"))
    heads = [k for k in w1 if k.startswith("head.")]
    differ = torch.cat([(w2[k] - w1[k]).abs().flatten() > 1e-5 for k in heads]).float().mean()
    moved = torch.cat([(w1[k] - w0[k]).abs().flatten() > 1e-5 for k in heads]).float().mean()
    assert differ < 0.005 and moved > 0.05, (float(differ), float(moved))
    assert all(torch.equal(w2[k], w1[k]) for k in w1 if not k.startswith("head."))


def test_world_model_and_grpo_from_a_lerobot_dataset(ckpts, tmp_path):
    from atomvla_core.data.lerobot import write_dataset
    from atomvla_core.train.world_model import run_world_model_training

    ds = write_dataset(tmp_path / "ds", synthetic_episodes(3, seed=7, frames=10, n_subtasks=2))
    cache = tmp_path / "latents"
    final = run_world_model_training(
        "tiny", tmp_path / "wm", steps=2, dataset=ds, progress=False, device="cpu", cache_dir=str(cache)
    )
    assert final["train_episodes"] + final["val_episodes"] == 3 and 0.0 <= final["ranking_acc_latent"] <= 1.0
    cached = sorted(cache.rglob("*.npy"))
    assert len(cached) == 3  # one file per episode, under the encoder's fingerprint
    stamps = [p.stat().st_mtime_ns for p in cached]
    res = run_grpo_training(
        ckpts / "sft",
        tmp_path / "wm",
        tmp_path / "grpo",
        steps=1,
        dataset=ds,
        state_stride=5,
        num_candidates=4,
        num_flow_steps=2,
        device="cpu",
        progress=False,
        latent_cache=str(cache),
    )
    assert res.history[0]["reward_mean"] < 0 and (tmp_path / "grpo" / "model.safetensors").is_file()
    # GRPO read the world model's encodings instead of encoding the frames again
    assert sorted(cache.rglob("*.npy")) == cached and [p.stat().st_mtime_ns for p in cached] == stamps
    with pytest.raises(FileNotFoundError, match="atomvla dataset export"):
        run_world_model_training("tiny", tmp_path / "x", steps=1, dataset=tmp_path / "missing")


def _grpo(ckpts, out, steps: int, *extra: str) -> subprocess.CompletedProcess:
    args = [a if a != "2" or i != GRPO_ARGS.index("--steps") + 1 else str(steps) for i, a in enumerate(GRPO_ARGS)]
    return _atomvla(
        "train", "grpo", "--init", str(ckpts / "sft"), "--world-model", str(ckpts / "wm"), "--out", str(out),
        *args, *extra,
    )  # fmt: skip


def _grpo_here(ckpts, out, steps: int, resume: bool = False):
    """The same run as _grpo, in this process (run_grpo_training is what the CLI calls; the CLI
    layer itself is checked by the other tests): no interpreter and model import per run."""
    return run_grpo_training(
        ckpts / "sft", ckpts / "wm", out, steps, synthetic=True, synthetic_episodes=2, state_stride=8,
        num_candidates=4, num_flow_steps=4, lr=1e-3, device="cpu", seed=0, resume=resume,
    )  # fmt: skip


def test_grpo_interrupted_and_resumed_equals_uninterrupted(ckpts, tmp_path):
    """4 steps in one go vs 2 steps, then --resume to 4: the same head, optimizer, metrics."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    _grpo_here(ckpts, whole, 4)
    _grpo_here(ckpts, cut, 2)
    assert (cut / "train_state" / "optimizer.safetensors").is_file()
    _grpo_here(ckpts, cut, 4, resume=True)
    w_whole, w_cut = load_file(str(whole / "model.safetensors")), load_file(str(cut / "model.safetensors"))
    worst = max(float((w_whole[k] - w_cut[k]).abs().max()) for k in w_whole)
    assert worst == 0.0, worst
    assert [r["step"] for r in read_metrics(cut)] == [1, 2, 3, 4]
    np.testing.assert_array_equal([r["loss"] for r in read_metrics(cut)], [r["loss"] for r in read_metrics(whole)])
    assert json.loads((cut / "config.json").read_text())["trained_steps"] == 4
    # the resumed run keeps pi_ref: the KL of step 3 is measured against the SFT head, as in `whole`
    np.testing.assert_array_equal(read_metrics(cut)[2]["kl"], read_metrics(whole)[2]["kl"])
    # nothing to resume / already done: errors that say so (the CLI prints them as one line)
    with pytest.raises(FileNotFoundError, match="no checkpoint to continue"):
        _grpo_here(ckpts, tmp_path / "none", 4, resume=True)
    with pytest.raises(ValueError, match="already at step 4"):
        _grpo_here(ckpts, cut, 4, resume=True)
