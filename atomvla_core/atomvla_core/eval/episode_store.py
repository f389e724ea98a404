"""Finished episodes of an evaluation on disk, one file pair each, so an interrupted `atomvla eval
sim` (or a study cell) resumes at the next unfinished episode instead of starting over.

    <dir>/run.json                      what was being evaluated (checkpoint, config without the
                                        throughput options): a rerun with other settings is refused
    <dir>/<perturbation>_seed<S>.json   SimEpisodeResult.to_dict() + the latencies and chunk times
    <dir>/<perturbation>_seed<S>.npz    its traces and final image (numpy, no pickle)
Files are written to a temporary name and renamed, so a kill mid-write leaves no half episode.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import EvalInputError
from .sim_types import SimEpisodeResult

# Options that change how fast a run goes, not what it measures (envs, workers), and the ones that
# only choose which episodes run: an episode's outcome depends on its own (perturbation, seed)
# alone, so a rerun with more seeds or another perturbation extends the run instead of refusing it.
THROUGHPUT_FIELDS = ("envs", "workers")
SELECTION_FIELDS = ("episodes", "seed", "perturbations")


def checkpoint_digest(checkpoint: str) -> str | None:
    """A hash of the checkpoint's weights: a folder retrained in place is another policy."""
    folder = Path(checkpoint.removeprefix("privileged:"))  # the label eval sim gives the privileged head
    files = sorted(folder.glob("*.safetensors")) + sorted(folder.glob("*.pt")) if folder.is_dir() else []
    if not files:
        return None  # the oracle, or a label that names no folder
    h = hashlib.blake2b(digest_size=16)
    for weights in files:
        with open(weights, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def run_identity(config, checkpoint: str) -> dict:
    cfg = {k: v for k, v in dataclasses.asdict(config).items() if k not in THROUGHPUT_FIELDS + SELECTION_FIELDS}
    doc: dict[str, Any] = {"checkpoint": checkpoint, "weights": checkpoint_digest(checkpoint), "config": cfg}
    if checkpoint and getattr(config, "trained_wording", False):
        from atomvla_core.subtasks.known_plans import trained_instructions, trained_plans

        # what the policy is told is part of the policy: a config.json edit changes it
        doc["wording"] = [list(trained_plans(checkpoint)), list(trained_instructions(checkpoint))]
    return json.loads(json.dumps(doc, default=list))


class EpisodeStore:
    def __init__(self, directory: str | Path, config, checkpoint: str) -> None:
        self.dir = Path(directory)
        self.identity = run_identity(config, checkpoint)
        self.dir.mkdir(parents=True, exist_ok=True)
        meta = self.dir / "run.json"
        if meta.is_file():
            saved = json.loads(meta.read_text())
            if saved != self.identity:
                changed = sorted(
                    k
                    for k in set(saved["config"]) | set(self.identity["config"])
                    if saved["config"].get(k) != self.identity["config"].get(k)
                ) + [k for k in ("checkpoint", "weights", "wording") if saved.get(k) != self.identity.get(k)]
                raise EvalInputError(
                    f"{self.dir} holds the episodes of another evaluation (differs in {', '.join(changed)}); "
                    "rerun it with the same options to resume, or pass --overwrite to start over"
                )
        else:
            _write_atomic(meta, json.dumps(self.identity, indent=1).encode())

    @staticmethod
    def _stem(perturbation: str, seed: int) -> str:
        return f"{perturbation}_seed{int(seed):05d}"

    def save(self, ep) -> None:
        stem = self.dir / self._stem(ep.perturbation, ep.seed)
        arrays = {
            "trace_times_s": ep.trace_times_s,
            "trace_command": ep.trace_command,
            "trace_measured": ep.trace_measured,
        }
        if ep.final_image is not None:
            arrays["final_image"] = ep.final_image
        tmp = stem.with_name(stem.name + ".npz.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, stem.with_suffix(".npz"))
        doc = {**ep.to_dict(), "latencies_s": list(ep.latencies_s), "chunk_times_s": list(ep.chunk_times_s)}
        _write_atomic(stem.with_suffix(".json"), json.dumps(doc).encode())  # last: marks the episode done

    def load_all(self) -> dict[tuple[str, int], object]:
        out: dict[tuple[str, int], object] = {}
        for js in sorted(self.dir.glob("*_seed*.json")):
            npz = js.with_suffix(".npz")
            if not npz.is_file():
                continue
            d = json.loads(js.read_text())
            with np.load(npz, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            ep = SimEpisodeResult(
                perturbation=d["perturbation"],
                seed=int(d["seed"]),
                instruction=d["instruction"],
                success=bool(d["success"]),
                time_to_success_s=d["time_to_success_s"],
                duration_s=d["duration_s"],
                end_reason=d["end_reason"],
                inferences=d["inferences"],
                chunks_accepted=d["chunks_accepted"],
                rejections=dict(d["rejections"]),
                last_rejection=d["last_rejection"],
                streamer=d["streamer"],
                latencies_s=list(d["latencies_s"]),
                subtask_events=list(d["subtask_events"]),
                final_subtask=d["final_subtask"],
                trace_times_s=arrays["trace_times_s"],
                trace_command=arrays["trace_command"],
                trace_measured=arrays["trace_measured"],
                chunk_times_s=list(d["chunk_times_s"]),
                final_image=arrays.get("final_image"),
                notes=list(d["notes"]),
                wall_s=d["wall_s"],
                object_to_target_m=d["object_to_target_m"],
                object_height_m=d["object_height_m"],
            )
            out[(ep.perturbation, ep.seed)] = ep
        return out


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
