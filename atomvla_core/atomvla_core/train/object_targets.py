"""Per-frame targets of the object-probe loss (model/object_probe.py), from the demos' sim layouts.

A sim demo records its task, layout seed and perturbation (data/provenance.py), and the layout is
deterministic in them (sim.tasks.make_layout), so where the bowl and the cube were put on the
table is known without re-running the episode. Targets per frame, in the base frame (metres):
[target_x, target_y, object_x, object_y]. The target (bowl) does not move, so it is valid on every
frame; the object (cube) is valid only during the first subtask ("Pick up"), before it travels with
the gripper. Episodes without a sim layout (teleop demos) have no valid target.
"""

from __future__ import annotations

import numpy as np

from atomvla_core.data.episode import Episode
from atomvla_core.model.object_probe import OBJECT_DIMS


def episode_object_targets(ep: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(T, 4) positions and (T, 4) validity (float 0/1) of one episode."""
    T = len(ep)
    values, valid = np.zeros((T, OBJECT_DIMS)), np.zeros((T, OBJECT_DIMS))
    prov = ep.meta.get("provenance") or {}
    task, seed = prov.get("task"), prov.get("seed")
    if not task or seed is None:
        return values, valid
    from atomvla_core.sim.tasks import get_task, make_layout

    try:
        t = get_task(task)
        lay = make_layout(task, int(seed), prov.get("perturbation") or "none")
    except (ValueError, KeyError):  # a task this version does not know: no targets rather than wrong ones
        return values, valid
    values[:] = [*lay.object(t.target_object).pos[:2], *lay.object(t.moved_object).pos[:2]]
    valid[:, :2] = 1.0
    pick_end = ep.subtasks[0].end_frame if ep.subtasks else 0
    valid[: pick_end + 1, 2:] = 1.0
    return values, valid


def target_statistics(targets: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of each target dimension over its valid frames (the probe's standardisation)."""
    v = np.concatenate([a for a, _ in targets])
    m = np.concatenate([b for _, b in targets])
    n = m.sum(0)
    if not n.all():
        raise ValueError("--object-loss: no demo has a sim layout to take object positions from (sim demos only)")
    mean = (v * m).sum(0) / n
    std = np.sqrt((((v - mean) ** 2) * m).sum(0) / n)
    return mean, std
