"""Resumable training state without pickle: optimizer tensors and RNG states in safetensors, the rest JSON.

    CKPT/train_state/
      trainer_state.json      step, trainer name and config, optimizer param_groups + parameter names
      optimizer.safetensors   "state/<param index>/<key>" (AdamW: step, exp_avg, exp_avg_sq)
      rng.safetensors         torch CPU (+ CUDA) generator states, numpy MT19937 keys

Used by every trainer (SFT, GRPO): save_train_state(dir, optimizer, names, step, extra) and
load_train_state(dir, optimizer, names) -> the JSON dict.
"""

from __future__ import annotations

import json
import random
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

STATE_FILE = "trainer_state.json"
OPTIMIZER_FILE = "optimizer.safetensors"
RNG_FILE = "rng.safetensors"


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, torch.Tensor):
        return v.item()
    return v


def save_train_state(
    directory: str | Path,
    optimizer: torch.optim.Optimizer,
    param_names: Sequence[str],
    step: int,
    extra: dict | None = None,
) -> None:
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for idx, st in sd["state"].items():
        for key, val in st.items():
            if isinstance(val, torch.Tensor):
                tensors[f"state/{idx}/{key}"] = val.detach().contiguous().cpu()
            else:
                scalars.setdefault(str(idx), {})[key] = _jsonable(val)
    save_file(tensors, str(directory / OPTIMIZER_FILE))
    groups = [{k: _jsonable(v) for k, v in g.items()} for g in sd["param_groups"]]

    rng = {"torch_cpu": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        for i, s in enumerate(torch.cuda.get_rng_state_all()):
            rng[f"torch_cuda_{i}"] = s
    np_state = np.random.get_state()  # noqa: NPY002 -- checkpointing the legacy global RNG for exact resume
    rng["numpy_keys"] = torch.from_numpy(np.asarray(np_state[1], dtype=np.int64))
    save_file(rng, str(directory / RNG_FILE))
    state = {
        "step": int(step),
        "param_names": list(param_names),
        "optimizer": {"class": type(optimizer).__name__, "param_groups": groups, "scalars": scalars},
        "numpy_rng": {"pos": int(np_state[2]), "has_gauss": int(np_state[3]), "cached_gaussian": float(np_state[4])},
        "python_rng": _jsonable(random.getstate()),
        **(extra or {}),
    }
    (directory / STATE_FILE).write_text(json.dumps(state, indent=1) + "\n")


def load_train_state(
    directory: str | Path, optimizer: torch.optim.Optimizer, param_names: Sequence[str], restore_rng: bool = True
) -> dict:
    directory = Path(directory)
    path = directory / STATE_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{directory}: no {STATE_FILE}; this checkpoint has no training state to resume "
            "(it was saved without one, or by another tool)"
        )
    state = json.loads(path.read_text())
    if list(param_names) != state["param_names"]:
        raise ValueError(
            f"{directory}: the trainable parameters differ from the saved run "
            f"({len(param_names)} now vs {len(state['param_names'])} saved); resume with the same "
            "config (backbone frozen or not, same model)"
        )
    opt = state["optimizer"]
    if opt["class"] != type(optimizer).__name__:
        raise ValueError(f"{directory}: saved optimizer {opt['class']}, now {type(optimizer).__name__}")
    tensors = load_file(str(directory / OPTIMIZER_FILE))
    per_param: dict[int, dict[str, Any]] = {}
    for key, val in tensors.items():
        _, idx, name = key.split("/", 2)
        per_param.setdefault(int(idx), {})[name] = val
    for idx, vals in opt["scalars"].items():
        per_param.setdefault(int(idx), {}).update(vals)
    groups = [dict(g, betas=tuple(g["betas"])) if "betas" in g else g for g in opt["param_groups"]]
    optimizer.load_state_dict({"state": per_param, "param_groups": groups})
    if restore_rng:
        rng = load_file(str(directory / RNG_FILE))
        torch.set_rng_state(rng["torch_cpu"])
        cuda = [rng[k] for k in sorted(rng) if k.startswith("torch_cuda_")]
        if cuda and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda)
        n = state["numpy_rng"]
        keys = rng["numpy_keys"].numpy().astype(np.uint32)
        np.random.set_state(("MT19937", keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))  # noqa: NPY002 -- the RNG saved above
        v, internal, gauss = state["python_rng"]
        random.setstate((v, tuple(internal), gauss))
    return state
