"""Data-parallel training over processes (torchrun), shared by every trainer.

    torchrun --nproc_per_node 4 -m atomvla_core.cli train sft ...          # one machine, 4 GPUs
    torchrun --nnodes 2 --node_rank R --master_addr HOST --nproc_per_node 4 -m atomvla_core.cli train sft ...

init_distributed() reads torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR/PORT);
without it the run is a single process and every helper here is a no-op. Backend: NCCL on CUDA,
gloo on CPU. Only the main process (rank 0) writes files and shows progress.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    device: torch.device = torch.device("cpu")
    backend: str | None = None  # None: not distributed

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def resolve_device(device: str | None) -> torch.device:
    if device in (None, "auto"):
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    d = torch.device(device)
    if d.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but torch sees no CUDA device")
    return d


def init_distributed(device: str | None = None) -> DistInfo:
    """Join the process group torchrun set up (or return a single-process DistInfo)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    base = resolve_device(device)
    if world <= 1:
        return DistInfo(device=base)
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if base.type == "cuda":
        torch.cuda.set_device(local_rank)
        dev, backend = torch.device("cuda", local_rank), "nccl"
    else:
        dev, backend = torch.device("cpu"), "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistInfo(rank=rank, local_rank=local_rank, world_size=world, device=dev, backend=backend)


def shutdown_distributed() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def barrier(info: DistInfo) -> None:
    if info.distributed:
        dist.barrier()


def all_reduce_mean(value: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean over processes (a copy; the input is left alone)."""
    out = value.detach().clone()
    if info.distributed:
        dist.all_reduce(out, op=dist.ReduceOp.SUM)
        out /= info.world_size
    return out


def wrap_ddp(module: nn.Module, info: DistInfo, find_unused_parameters: bool = False) -> nn.Module:
    """DistributedDataParallel when distributed (rank 0's parameters are broadcast at wrap), else as is."""
    if not info.distributed:
        return module
    from torch.nn.parallel import DistributedDataParallel as DDP

    ids = [info.local_rank] if info.device.type == "cuda" else None
    return DDP(module, device_ids=ids, find_unused_parameters=find_unused_parameters)


def unwrap(module: nn.Module) -> nn.Module:
    from torch.nn.parallel import DistributedDataParallel as DDP

    return module.module if isinstance(module, DDP) else module


def shard_units(module: nn.Module) -> list[nn.Module]:
    """The policy's FSDP units, innermost first: each vision block and text decoder layer of the
    Qwen3-VL backbone, each DiT block of the head (the root module takes everything else)."""
    units: list[nn.Module] = []
    for name in ("backbone.vlm.visual.blocks", "backbone.vlm.language_model.layers", "head.blocks"):
        try:
            units.extend(module.get_submodule(name))  # type: ignore[arg-type]
        except AttributeError:
            continue  # a model without that part (e.g. a frozen backbone left out)
    return units


def wrap_fsdp(module: nn.Module, info: DistInfo, bf16: bool = False) -> nn.Module:
    """FSDP2 (torch.distributed.fsdp.fully_shard) per layer/block, then the root: parameters,
    gradients and optimizer state are sharded over the processes. bf16: parameters computed in
    bf16, gradients reduced in fp32 (MixedPrecisionPolicy); else everything in fp32. In place:
    the parameters become DTensors, so build the optimizer after this."""
    if not info.distributed:
        return module
    from torch.distributed.fsdp import MixedPrecisionPolicy, fully_shard

    mp = (
        MixedPrecisionPolicy(param_dtype=torch.bfloat16, reduce_dtype=torch.float32) if bf16 else MixedPrecisionPolicy()
    )
    for unit in shard_units(module):
        fully_shard(unit, mp_policy=mp)
    fully_shard(module, mp_policy=mp)
    return module


def full_state_dict(module: nn.Module, info: DistInfo) -> dict[str, torch.Tensor]:
    """The consolidated (unsharded) state dict on the CPU; a collective: every process calls it.
    Only rank 0's copy is complete (the others get an empty dict)."""
    from torch.distributed.checkpoint.state_dict import StateDictOptions, get_model_state_dict

    state = get_model_state_dict(module, options=StateDictOptions(full_state_dict=True, cpu_offload=True))
    return {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
