"""Policy checkpoints: a self-contained directory, no pickle anywhere.

    CKPT/
      config.json               {"format": "atomvla-policy", "format_version": 1, "policy": PolicyConfig, ...}
      model.safetensors         backbone.vlm.* + head.* (only head.* when saved with include_backbone=False:
                                then the frozen backbone reloads from policy.backbone.weights_dir)
      normalization.json        state/action offset + scale per dim (grippers fixed 0..100 -> -1..1)
      tokenizer/                tokenizer.json + tokenizer_config.json (the tiny BPE or Qwen's own)
      preprocessor_config.json  pixel normalisation and patch geometry
      train_state/              optional, written by the trainers (optimizer.safetensors, trainer_state.json, rng)

Loading refuses any pickle file (.pt/.pth/.bin/.pkl/.pickle/.ckpt, pickle magic bytes, or a torch
zip archive) anywhere in the directory: unpickling runs arbitrary code. torch.load is never used.
"""

from __future__ import annotations

import json
import shutil
import struct
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from atomvla_core.model.config import PolicyConfig
from atomvla_core.model.normalization import Normalizer
from atomvla_core.model.processor import PolicyProcessor

FORMAT = "atomvla-policy"
FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TRAIN_STATE_DIR = "train_state"
PICKLE_SUFFIXES = frozenset({".pt", ".pth", ".bin", ".pkl", ".pickle", ".ckpt", ".joblib"})


class CheckpointError(ValueError):
    """A checkpoint directory that cannot (or must not) be loaded."""


class PickleRefusedError(CheckpointError):
    pass


def _looks_like_pickle(head: bytes) -> bool:
    return len(head) >= 2 and head[0] == 0x80 and 2 <= head[1] <= 5  # PROTO opcode, protocols 2..5


def _valid_safetensors(path: Path) -> bool:
    with open(path, "rb") as f:
        raw = f.read(8)
        if len(raw) < 8:
            return False
        (n,) = struct.unpack("<Q", raw)
        if n <= 0 or n > path.stat().st_size - 8:
            return False
        return f.read(1) == b"{"


def find_pickles(directory: str | Path) -> list[tuple[Path, str]]:
    """Every file under `directory` that is or may be a pickle, with the reason."""
    found = []
    for p in sorted(Path(directory).rglob("*")):
        if not p.is_file():
            continue
        if p.suffix.lower() in PICKLE_SUFFIXES:
            found.append((p, f"{p.suffix} files are pickles"))
            continue
        with open(p, "rb") as f:
            head = f.read(2)
        if p.suffix == ".safetensors":
            if not _valid_safetensors(p):
                found.append((p, "not a safetensors file" + (" (pickle bytes)" if _looks_like_pickle(head) else "")))
        elif _looks_like_pickle(head):
            found.append((p, "starts with pickle magic bytes"))
        elif head == b"PK" and zipfile.is_zipfile(p):
            with zipfile.ZipFile(p) as z:
                if any(n.endswith(".pkl") for n in z.namelist()):
                    found.append((p, "zip archive holding a pickle (torch.save format)"))
    return found


def refuse_pickles(directory: str | Path) -> None:
    found = find_pickles(directory)
    if found:
        lines = "; ".join(f"{p.relative_to(directory)}: {why}" for p, why in found)
        raise PickleRefusedError(
            f"refusing checkpoint {directory}: it contains pickle data ({lines}). Unpickling can run arbitrary "
            "code; AtomVLA checkpoints hold only safetensors and JSON. Remove the file(s) or re-export the weights "
            "as safetensors."
        )


def is_policy_checkpoint(path: str | Path) -> bool:
    try:
        return json.loads((Path(path) / CONFIG_FILE).read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def read_checkpoint_config(path: str | Path) -> tuple[PolicyConfig, dict]:
    path = Path(path)
    cfg_path = path / CONFIG_FILE
    if not cfg_path.is_file():
        raise CheckpointError(f"{path}: no {CONFIG_FILE}; not an AtomVLA policy checkpoint")
    meta = json.loads(cfg_path.read_text())
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{cfg_path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{cfg_path}: format_version {meta.get('format_version')}, this code reads {FORMAT_VERSION}"
        )
    try:
        return PolicyConfig.from_dict(meta["policy"]), meta
    except ValueError as e:
        raise CheckpointError(f"{cfg_path}: {e}") from e


def read_training_data(path: str | Path) -> dict | None:
    """config.json's "training_data" (task, seeds, perturbations, episodes: data/provenance.py) of
    any AtomVLA checkpoint directory; None when it records none (checkpoints saved before it did)."""
    cfg_path = Path(path) / CONFIG_FILE
    if not cfg_path.is_file():
        raise CheckpointError(f"{path}: no {CONFIG_FILE}; not an AtomVLA checkpoint")
    try:
        meta = json.loads(cfg_path.read_text())
    except (OSError, ValueError) as e:
        raise CheckpointError(f"{cfg_path}: unreadable ({e})") from None
    data = meta.get("training_data") if isinstance(meta, dict) else None
    if data is not None and not isinstance(data, dict):
        raise CheckpointError(f"{cfg_path}: training_data must be an object, got {type(data).__name__}")
    return data


def save_policy(
    policy,
    path: str | Path,
    *,
    include_backbone: bool = True,
    dtype: torch.dtype | None = None,
    extra: Callable[[Path], None] | None = None,
    metadata: dict | None = None,
    state_dict: dict[str, torch.Tensor] | None = None,
) -> Path:
    """Write `policy` to directory `path` (replaced atomically: a crash leaves the old one intact).
    `extra(tmpdir)` may add files (the trainers' train_state/) before the swap. `state_dict`: the
    weights to write instead of policy.state_dict() (a sharded model's consolidated full state)."""
    path = Path(path)
    if path.exists() and not is_policy_checkpoint(path) and (not path.is_dir() or any(path.iterdir())):
        raise CheckpointError(
            f"refusing to replace {path}: it exists and is not an AtomVLA policy checkpoint "
            "(saving swaps the whole directory); choose another output path"
        )
    if include_backbone is False and policy.config.backbone.weights_dir is None:
        raise CheckpointError("include_backbone=False needs backbone.weights_dir to reload the backbone from")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        state = {
            k: v.detach().to(dtype or v.dtype).contiguous().cpu()
            for k, v in (policy.state_dict() if state_dict is None else state_dict).items()
            if include_backbone or not k.startswith("backbone.")
        }
        save_file(state, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        meta = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "policy": policy.config.to_dict(),
            "backbone_weights": "inline" if include_backbone else "weights_dir",
            "parameters": sum(p.numel() for p in policy.parameters()),
            **(metadata or {}),
        }
        (tmp / CONFIG_FILE).write_text(json.dumps(meta, indent=1) + "\n")
        policy.normalizer.save(tmp)
        policy.processor.save(tmp)
        if extra is not None:
            extra(tmp)
        old = path.with_name(f".{path.name}.old")
        if old.exists():
            shutil.rmtree(old)
        if path.exists():
            path.rename(old)
        tmp.rename(path)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def load_policy(
    path: str | Path,
    *,
    device: str | torch.device = "cpu",
    dtype: torch.dtype | None = None,
    weights_dir: str | Path | None = None,
):
    """Rebuild the policy saved at `path` (identical outputs). weights_dir overrides where a checkpoint
    saved without its backbone finds the Qwen3-VL weights."""
    from atomvla_core.model.policy import AtomVLAPolicy

    path = Path(path)
    if not path.is_dir():
        raise CheckpointError(
            f"{path}: not a directory; a policy checkpoint is a directory with {CONFIG_FILE} and {WEIGHTS_FILE}"
        )
    refuse_pickles(path)
    config, meta = read_checkpoint_config(path)
    weights = path / WEIGHTS_FILE
    if not weights.is_file():
        raise CheckpointError(f"{path}: no {WEIGHTS_FILE}")
    inline = meta.get("backbone_weights", "inline") == "inline"
    if not inline:
        wd = weights_dir or config.backbone.weights_dir
        if wd is None or not Path(wd).is_dir():
            raise CheckpointError(
                f"{path} was saved without its backbone; pass weights_dir= the local Qwen3-VL "
                f"directory (recorded: {config.backbone.weights_dir})"
            )
        config = config.replace(**{"backbone.weights_dir": str(wd)})
    processor = PolicyProcessor.load(config.backbone, path)
    normalizer = Normalizer.load(path)
    with torch.device(device):
        policy = AtomVLAPolicy.build(
            config, pretrained=not inline, normalizer=normalizer, processor=processor, init_weights=False
        )
    with safe_open(str(weights), framework="pt") as f:
        keys = set(f.keys())
    state = load_file(str(weights), device=str(device))
    expected = {k for k in policy.state_dict() if inline or not k.startswith("backbone.")}
    missing, unexpected = expected - keys, keys - expected
    if missing or unexpected:
        raise CheckpointError(
            f"{weights}: weights do not match the config (missing {sorted(missing)[:5]}..., "
            f"unexpected {sorted(unexpected)[:5]}...)"
        )
    policy.load_state_dict(state, strict=inline)
    del state
    if dtype is not None:
        policy.cast_parameters(dtype)
    from atomvla_core.subtasks.known_plans import InstructionMap

    policy.instruction_map = InstructionMap.from_checkpoint(path)
    return policy.eval()
