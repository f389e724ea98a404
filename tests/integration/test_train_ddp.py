"""DDP is real: `torchrun --nproc_per_node 2` (gloo, loopback) trains the same parameters as one
process with the same global batch."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from atomvla_core.model.config import get_policy_config
from atomvla_core.train.metrics import read_metrics
from atomvla_core.train.sft import SFTConfig, train_sft
from atomvla_core.train.synthetic import synthetic_episodes

pytestmark = pytest.mark.slow
STEPS, GLOBAL_BATCH = 3, 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _single_process(out, batch_size):
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = SFTConfig(
            steps=STEPS, batch_size=batch_size, diffusion_repeats=2, lr=1e-3, device="cpu", progress=False, seed=0
        )
        return train_sft(get_policy_config("tiny"), synthetic_episodes(2, length=8, seed=0), out, cfg)
    finally:
        torch.set_num_threads(n)


def _torchrun_sft(out, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo", PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc_per_node", "2"]
    cmd += ["--master_addr", "127.0.0.1", "--master_port", str(_free_port()), "-m", "atomvla_core.cli", "train", "sft"]
    cmd += ["--config", "tiny", "--synthetic", "--episodes", "2", "--episode-length", "8", "--steps", str(STEPS)]
    cmd += ["--batch-size", str(GLOBAL_BATCH // 2), "--repeats", "2", "--lr", "1e-3", "--out", str(out)]
    cmd += ["--device", "cpu", "--no-progress", "--seed", "0", *extra]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)


def test_fsdp2_sharded_training_matches_one_process_and_writes_a_full_checkpoint(tmp_path):
    """--strategy fsdp (fully_shard per backbone layer and DiT block, gloo): parameter by parameter
    the same as one process with the global batch, to fp32 reduction-order round-off."""
    proc = _torchrun_sft(tmp_path / "fsdp2", "--strategy", "fsdp")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    one = _single_process(tmp_path / "one", GLOBAL_BATCH)
    w2, w1 = load_file(tmp_path / "fsdp2" / "model.safetensors"), load_file(tmp_path / "one" / "model.safetensors")
    assert set(w2) == set(w1) and all(w2[k].shape == w1[k].shape for k in w1)  # consolidated, not shards
    worst = max(float((w2[k] - w1[k]).abs().max()) for k in w1)
    moved = max(float((w2[k] - w0).abs().max()) for k, w0 in _initial_weights().items())
    print(f"max |theta_fsdp2 - theta_1proc| = {worst:.2e} (training moved the weights by {moved:.2e})")
    assert worst < 1e-5 and moved > 1e-3
    np.testing.assert_allclose([r["loss"] for r in read_metrics(tmp_path / "fsdp2")], one.losses, rtol=1e-5)
    # the consolidated checkpoint loads for inference like any other
    from atomvla_core.model.checkpoint import load_policy

    assert load_policy(tmp_path / "fsdp2").config.name == "tiny"


def _initial_weights() -> dict[str, torch.Tensor]:
    from atomvla_core.model.policy import AtomVLAPolicy

    torch.manual_seed(0)  # train_sft seeds the init the same way
    return {k: v.detach().clone() for k, v in AtomVLAPolicy.build(get_policy_config("tiny")).state_dict().items()}


def test_two_gloo_processes_match_one_process_with_the_same_global_batch(tmp_path):
    out2 = tmp_path / "ddp2"
    env = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo", PYTHONUNBUFFERED="1")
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
        "sft",
        "--config",
        "tiny",
        "--synthetic",
        "--episodes",
        "2",
        "--episode-length",
        "8",
        "--steps",
        str(STEPS),
        "--batch-size",
        str(GLOBAL_BATCH // 2),
        "--repeats",
        "2",
        "--lr",
        "1e-3",
        "--out",
        str(out2),
        "--device",
        "cpu",
        "--no-progress",
        "--seed",
        "0",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.count("sft -> ") == 1  # only rank 0 reports

    one = _single_process(tmp_path / "one", GLOBAL_BATCH)
    _single_process(tmp_path / "half", GLOBAL_BATCH // 2)  # what rank 0 alone would have trained

    w2, w1, wh = (load_file(p / "model.safetensors") for p in (out2, tmp_path / "one", tmp_path / "half"))
    assert set(w2) == set(w1)
    worst = max(float((w2[k] - w1[k]).abs().max()) for k in w1)
    moved = max(float((wh[k] - w1[k]).abs().max()) for k in w1)
    print(f"max |theta_ddp2 - theta_1proc| = {worst:.2e}; a half batch differs by {moved:.2e}")
    assert worst < 1e-5
    assert moved > 100 * max(worst, 1e-7)  # rank 1's half of the batch really contributed

    logged = read_metrics(out2)  # rank 0 alone wrote the log, with the global mean loss
    assert [r["step"] for r in logged] == list(range(1, STEPS + 1))
    np.testing.assert_allclose([r["loss"] for r in logged], one.losses, rtol=1e-5)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def _sft_cmd(out, nproc: int, steps: int, *extra: str) -> list[str]:
    cmd = [sys.executable, "-m", "atomvla_core.cli", "train", "sft"]
    if nproc > 1:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc_per_node", str(nproc)]
        cmd += ["--master_addr", "127.0.0.1", "--master_port", str(_free_port()), "-m", "atomvla_core.cli"]
        cmd += ["train", "sft"]
    cmd += ["--config", "tiny", "--synthetic", "--episodes", "2", "--episode-length", "8", "--steps", str(steps)]
    cmd += ["--batch-size", str(GLOBAL_BATCH // nproc), "--repeats", "2", "--lr", "1e-3", "--out", str(out)]
    cmd += ["--device", "cpu", "--no-progress", "--seed", "0", "--strategy", "fsdp", *extra]
    return cmd


def _run(cmd: list[str]) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", GLOO_SOCKET_IFNAME="lo", PYTHONUNBUFFERED="1")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def test_fsdp2_resume_from_sharded_checkpoint_continues_exactly_and_reshards(tmp_path):
    """Interrupted at step 2 of 4 (--stop-after), resumed from the DCP shards: the same weights and
    losses as the uninterrupted run; resumed by one process instead of two, the shards are re-cut
    on load and the run still ends at the same weights (fp32 round-off)."""
    _run(_sft_cmd(tmp_path / "whole", 2, 4))
    _run(_sft_cmd(tmp_path / "cut", 2, 4, "--stop-after", "2"))
    shards = sorted((tmp_path / "cut" / "train_state" / "sharded").glob("shard-*.safetensors"))  # one per rank
    assert len(shards) == 2 and not (tmp_path / "cut" / "train_state" / "optimizer.safetensors").exists()
    shutil.copytree(tmp_path / "cut", tmp_path / "cut1")
    _run(_sft_cmd(tmp_path / "cut", 2, 4, "--resume"))
    _run(_sft_cmd(tmp_path / "cut1", 1, 4, "--resume"))
    whole = load_file(tmp_path / "whole" / "model.safetensors")
    for run, tol in (("cut", 1e-7), ("cut1", 1e-5)):
        w = load_file(tmp_path / run / "model.safetensors")
        worst = max(float((w[k] - whole[k]).abs().max()) for k in whole)
        print(f"{run}: max |theta_resumed - theta_uninterrupted| = {worst:.2e}")
        assert worst <= tol, (run, worst)
        assert [r["step"] for r in read_metrics(tmp_path / run)] == [1, 2, 3, 4]
    np.testing.assert_allclose(
        [r["loss"] for r in read_metrics(tmp_path / "cut")], [r["loss"] for r in read_metrics(tmp_path / "whole")]
    )


def test_resume_with_the_other_strategy_is_refused_naming_it(tmp_path):
    _run(_sft_cmd(tmp_path / "f", 1, 2, "--stop-after", "1"))
    cmd = [c for c in _sft_cmd(tmp_path / "f", 1, 2, "--resume") if c not in ("--strategy", "fsdp")]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "--strategy fsdp" in proc.stderr + proc.stdout, proc.stderr[-2000:]
