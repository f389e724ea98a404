"""Which distractor episodes fail, and next to what: an `eval sim` report's distractor episodes joined
with their layouts (rebuilt from (task, seed, perturbation), the same function the sim used).

    .venv/bin/python scripts/analyse_distractors.py REPORT_DIR [--perturbation distractor]

Prints success by each distractor object present, by the nearest distractor's distance to the cube
(and to the bowl), by whether a distractor sits on the cube's arm's side, and the failure kinds
(cube held up at the end / moved toward the bowl but not in it /
not brought toward the bowl), with the same seeds' `none` episodes when the report has
them (the layout without distractors: is the failure the distractor's or the layout's?).
Prints, does not change anything.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from atomvla_core.sim.tasks import make_layout


def _episodes(report: Path) -> list[dict]:
    doc = json.loads((report / "metrics.json").read_text())
    return doc["episodes"]


def _row(label: str, outcomes: list[bool], width: int = 34) -> str:
    n, k = len(outcomes), sum(outcomes)
    return f"  {label:<{width}} {k:3d}/{n:<3d} = {100 * k / n:5.1f} %" if n else f"  {label:<{width}}   -"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", type=Path, help="an `atomvla eval sim` output folder (its metrics.json)")
    ap.add_argument("--perturbation", default="distractor")
    a = ap.parse_args()
    eps = _episodes(a.report)
    none = {e["seed"]: bool(e["success"]) for e in eps if e["perturbation"] == "none"}
    rows = [e for e in eps if e["perturbation"] == a.perturbation]
    if not rows:
        raise SystemExit(f"{a.report}: no {a.perturbation!r} episodes")
    by_object: dict[str, list[bool]] = defaultdict(list)
    by_near: dict[str, list[bool]] = defaultdict(list)
    by_near_bowl: dict[str, list[bool]] = defaultdict(list)
    same_side: dict[str, list[bool]] = defaultdict(list)
    kinds: dict[str, int] = defaultdict(int)
    paired: dict[str, int] = defaultdict(int)
    task = "cube_to_bowl"
    for e in rows:
        ok = bool(e["success"])
        layout = make_layout(e.get("task", task), int(e["seed"]), a.perturbation)
        objs = {o.name: o for o in layout.objects}
        cube, bowl = objs["red_cube"].xy, objs["bowl"].xy
        extras = [o for n, o in objs.items() if n.startswith(("distractor_", "train_"))]
        for o in extras:
            by_object[o.description].append(ok)
        d_cube = min((float(np.linalg.norm(o.xy - cube)) for o in extras), default=np.inf)
        d_bowl = min((float(np.linalg.norm(o.xy - bowl)) for o in extras), default=np.inf)
        bucket = lambda d: "< 10 cm" if d < 0.10 else "10-20 cm" if d < 0.20 else ">= 20 cm"  # noqa: E731
        by_near[bucket(d_cube)].append(ok)
        by_near_bowl[bucket(d_bowl)].append(ok)
        side = np.sign(cube[1])
        same_side[
            "a distractor on the cube's side" if any(np.sign(o.xy[1]) == side for o in extras) else "none on its side"
        ].append(ok)
        if not ok:
            h, d_end = e.get("object_height_m"), e.get("object_to_target_m")
            if h is not None and h > 0.03:
                kinds["cube still held up at the end"] += 1
            elif d_end is not None and float(np.linalg.norm(cube - bowl)) - d_end > 0.03:
                kinds["cube moved toward the bowl, not in it"] += 1
            else:
                kinds["cube not brought toward the bowl"] += 1
        if e["seed"] in none:
            paired[f"none {'ok' if none[e['seed']] else 'fail'} / {a.perturbation} {'ok' if ok else 'fail'}"] += 1
    print(f"{a.report}: {len(rows)} {a.perturbation} episodes, {sum(e['success'] for e in rows)} successes")
    print("by distractor present:")
    for k in sorted(by_object):
        print(_row(k, by_object[k]))
    print("by the nearest distractor's distance to the cube:")
    for k in ("< 10 cm", "10-20 cm", ">= 20 cm"):
        print(_row(k, by_near[k]))
    print("by the nearest distractor's distance to the bowl:")
    for k in ("< 10 cm", "10-20 cm", ">= 20 cm"):
        print(_row(k, by_near_bowl[k]))
    for k, v in sorted(same_side.items()):
        print(_row(k, v))
    print("failures:", dict(kinds))
    if paired:
        print("paired with the same seed's none episode:", dict(sorted(paired.items())))


if __name__ == "__main__":
    main()
