"""Resumable state of an FSDP2 run: model + optimizer shards through torch.distributed.checkpoint.

    CKPT/train_state/
      trainer_state.json   step, "strategy": "fsdp", world size, parameter names, trainer config
      sharded/             a DCP checkpoint in safetensors (HuggingFaceStorageWriter, one file
                           per rank, each holding its shards and their offsets): "model.<name>"
                           and "optim.<name>.<exp_avg|exp_avg_sq|step>", keyed by parameter name
                           as get_state_dict gives them; the optimizer's param_groups (plain
                           numbers) are in trainer_state.json

Every rank writes its own shards (no rank ever holds the whole optimizer state, which is the point
at paper scale: ~71 GiB of AdamW moments for the 4B config), so the staging directory must be on
a file system every rank sees (one machine, or a shared mount across nodes). DCP records the
global shape of each tensor, so a run saved with N processes resumes with M: the shards are
re-cut on load (a documented re-shard, not an error). A checkpoint written by a DDP run (one
optimizer file, train_state.py) is refused with a message that names the strategy to use.
DCP's default format pickles its metadata and non-tensor values; the project's checkpoints hold
no pickle (checkpoint.py refuses them), hence the safetensors storage and JSON for the rest.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch
from torch import nn

SHARDED_DIR = "sharded"
STATE_FILE = "trainer_state.json"  # the same name as train_state.py's, so a reader can tell them apart


def _flat(model: nn.Module, optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict, dict]:
    """{"model.<fqn>" | "optim.<fqn>.<key>": tensor (DTensor when sharded)}, and the two state
    dicts whose tensors they are (DCP loads in place: filling the flat dict fills those)."""
    from torch.distributed.checkpoint.state_dict import get_state_dict

    sds: tuple[Any, Any] = get_state_dict(model, optimizer)  # initialises an empty optimizer's state
    model_sd, optim_sd = sds
    flat: dict[str, torch.Tensor] = {f"model.{k}": v for k, v in model_sd.items()}
    for fqn, st in optim_sd["state"].items():
        for key, val in st.items():
            if not isinstance(val, torch.Tensor):
                raise TypeError(f"optimizer state {fqn}.{key} is {type(val).__name__}, not a tensor")
            flat[f"optim.{fqn}.{key}"] = val
    return flat, model_sd, optim_sd


def save_sharded_state(model: nn.Module, optimizer: torch.optim.Optimizer, staging: Path) -> list[dict]:
    """Collective: every rank writes its shards of model and optimizer into `staging`; returns
    the optimizer's param_groups (for finish_sharded_state's JSON)."""
    import torch.distributed.checkpoint as dcp
    from torch.distributed.checkpoint import HuggingFaceStorageWriter

    flat, _, optim_sd = _flat(model, optimizer)
    dcp.save(flat, storage_writer=HuggingFaceStorageWriter(path=str(staging), save_distributed=True))
    return [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in optim_sd["param_groups"]]


def finish_sharded_state(
    staging: Path,
    directory: Path,
    param_groups: list[dict],
    param_names: list[str],
    step: int,
    world_size: int,
    extra: dict,
) -> None:
    """(main rank, after save_sharded_state returned everywhere) move the shards into
    `directory` (a checkpoint's train_state/) and write its trainer_state.json."""
    directory.mkdir(parents=True, exist_ok=True)
    shutil.move(str(staging), str(directory / SHARDED_DIR))
    state = {
        "step": int(step),
        "strategy": "fsdp",
        "world_size": int(world_size),
        "param_names": list(param_names),
        "param_groups": param_groups,
        **extra,
    }
    (directory / STATE_FILE).write_text(json.dumps(state, indent=1) + "\n")


def read_strategy(directory: Path) -> str:
    """ "fsdp" for a sharded train state, "ddp" for train_state.py's one-file optimizer state."""
    path = Path(directory) / STATE_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{directory}: no {STATE_FILE}; this checkpoint has no training state to resume")
    return str(json.loads(path.read_text()).get("strategy", "ddp"))


def load_sharded_state(
    directory: Path, model: nn.Module, optimizer: torch.optim.Optimizer, param_names: list[str], world_size: int
) -> dict:
    """Collective: read the shards saved by save_sharded_state into the (FSDP-wrapped or plain)
    model and its optimizer; returns trainer_state.json. Another world size re-shards."""
    import torch.distributed.checkpoint as dcp
    from torch.distributed.checkpoint import HuggingFaceStorageReader
    from torch.distributed.checkpoint.state_dict import set_state_dict

    directory = Path(directory)
    state = json.loads((directory / STATE_FILE).read_text())
    if state.get("strategy") != "fsdp" or not (directory / SHARDED_DIR).is_dir():
        raise ValueError(
            f"--resume --strategy fsdp: {directory} holds the state of a --strategy "
            f"{state.get('strategy', 'ddp')} run (one optimizer file, not shards); resume it with that strategy"
        )
    if list(param_names) != state["param_names"]:
        raise ValueError(
            f"{directory}: the trainable parameters differ from the saved run ({len(param_names)} now vs "
            f"{len(state['param_names'])} saved); resume with the same config"
        )
    flat, model_sd, optim_sd = _flat(model, optimizer)
    dcp.load(flat, storage_reader=HuggingFaceStorageReader(str(directory / SHARDED_DIR)))
    groups = [dict(g, betas=tuple(g["betas"])) if "betas" in g else g for g in state["param_groups"]]
    if [g["params"] for g in groups] != [g["params"] for g in optim_sd["param_groups"]]:
        raise ValueError(f"{directory}: the optimizer's parameter groups differ from the saved run's")
    optim_sd["param_groups"] = groups
    set_state_dict(model, optimizer, model_state_dict=model_sd, optim_state_dict=optim_sd)
    state["resharded_from"] = int(state["world_size"]) if int(state["world_size"]) != world_size else None
    return state
