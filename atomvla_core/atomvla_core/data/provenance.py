"""Training-data provenance: which task, layout seeds and perturbations an episode (and so a
checkpoint) came from, so `eval sim` can refuse to score a policy on layouts it trained on.

Per episode (sim collect writes it into the MCAP metadata as sim_task / sim_seed / sim_perturbation;
dataset export carries it into meta/episodes as the atomvla/* columns):
    {"source": "scripted_expert", "task": "cube_to_bowl", "seed": 12, "perturbation": "none"}
A teleop recording has no seed: {"source": "teleop", "task": None, "seed": None, "perturbation": None}.

Per checkpoint (config.json "training_data", summarize_training_data):
    {"task": "cube_to_bowl", "seeds": [0, 1, ...], "perturbations": ["none"], "episodes": 20}
"seeds" is absent when no episode had one (teleop only): then there is nothing to check against;
"unseeded_episodes" counts the episodes without a seed when seeded and unseeded ones are mixed.

A checkpoint made from another (`train sft --init`, `train grpo`) and one scored by a world model
also saw their data: with_lineage adds "lineage_seeds", the union of the layout seeds of the
checkpoint and every ancestor (world models included), and "ancestors", one line per ancestor.
`eval sim` checks its seeds against lineage_seeds (all_training_seeds).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

PROVENANCE_COLUMNS = {
    "source": "atomvla/source",
    "task": "atomvla/task",
    "seed": "atomvla/seed",
    "perturbation": "atomvla/perturbation",
}


def episode_provenance(source: str = "", extra: Mapping[str, str] | None = None) -> dict:
    """Provenance of one recorded episode from its MCAP metadata (source + extra fields)."""
    extra = extra or {}
    seed = extra.get("sim_seed")
    try:
        seed_i = int(seed) if seed not in (None, "") else None
    except ValueError:
        seed_i = None  # a hand-edited metadata record: treat as unseeded rather than guess
    return {
        "source": source or None,
        "task": extra.get("sim_task") or None,
        "seed": seed_i,
        "perturbation": extra.get("sim_perturbation") or None,
    }


def provenance_from_row(row: Mapping) -> dict | None:
    """Provenance from a meta/episodes row; None for datasets written before the columns existed."""
    if not any(c in row for c in PROVENANCE_COLUMNS.values()):
        return None
    out = {k: row.get(c) for k, c in PROVENANCE_COLUMNS.items()}
    if out["seed"] is not None:
        out["seed"] = int(out["seed"])
    return out


def summarize_training_data(provenances: Iterable[Mapping | None]) -> dict:
    """The checkpoint's "training_data" record from the per-episode provenances (None = unknown)."""
    provs = list(provenances)
    tasks = sorted({p["task"] for p in provs if p and p.get("task")})
    seeds = sorted({int(p["seed"]) for p in provs if p and p.get("seed") is not None})
    perts = sorted({p["perturbation"] for p in provs if p and p.get("perturbation")})
    sources = sorted({p["source"] for p in provs if p and p.get("source")})
    out: dict = {"episodes": len(provs)}
    if tasks:
        out["task"] = tasks[0] if len(tasks) == 1 else tasks
    if seeds:
        out["seeds"] = seeds
    if perts:
        out["perturbations"] = perts
    if sources:
        out["sources"] = sources
    unseeded = sum(1 for p in provs if not p or p.get("seed") is None)
    if seeds and unseeded:
        out["unseeded_episodes"] = unseeded
    return out


def all_training_seeds(record: Mapping | None) -> set[int]:
    """Every layout seed a checkpoint or any of its ancestors trained on."""
    if not record:
        return set()
    return {int(v) for v in record.get("seeds", ())} | {int(v) for v in record.get("lineage_seeds", ())}


def with_lineage(record: Mapping, ancestor: Mapping | None, path: str, role: str) -> dict:
    """`record` plus what an ancestor (a checkpoint it started from, or a world model it was
    scored by) trained on: its seeds join lineage_seeds, and it is listed under ancestors. An
    ancestor without a record is listed as such (eval then cannot rule its seeds out)."""
    out = dict(record)
    seeds = all_training_seeds(out) | all_training_seeds(ancestor)
    if seeds:
        out["lineage_seeds"] = sorted(seeds)
    entry: dict = {"path": str(path), "role": role}
    if ancestor is None:
        entry["recorded"] = False
    else:
        entry["seeds"] = len(all_training_seeds(ancestor))
        if ancestor.get("perturbations"):  # the pools a warm start saw through its ancestor
            entry["perturbations"] = list(ancestor["perturbations"])
    out["ancestors"] = [*out.get("ancestors", ()), entry, *(ancestor or {}).get("ancestors", ())]
    return out
