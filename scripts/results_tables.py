#!/usr/bin/env python3
"""Tables of docs/results.md from the per-cell JSON (results/*/cells.json), tests included.

    python scripts/results_tables.py add RUN [RUN ...] --row NAME [--setting S] [--checkpoint C]
        cells from `eval sim` report folders (their metrics.json): one per perturbation plus the
        seed-clustered GE cell; several RUNs with --setting are combined into one cell
    python scripts/results_tables.py render            print every table of results/tables.json, the
                                                       LIBERO table (results/libero/*.json), the experts'
                                                       success (results/experts/*.json) and the world
                                                       model's reward against the sim
                                                       (results/study/reward_check/*.json)
    python scripts/results_tables.py check             exit 1 unless docs/results.md holds them as rendered
    python scripts/results_tables.py write             put them into docs/results.md between their markers

A table sits in docs/results.md between `<!-- table:NAME -->` and `<!-- /table -->`; results/tables.json
says, per NAME, its cells file (default --cells) and its kind (atomvla_core/study/cells.py): a comparison
(default: the task, the two rows compared, the settings and labels), a study table (rows, tasks, setting,
labels, the paper's figures) or the claims' paired tests (tasks, settings; the pairs of study/pipeline.py).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "atomvla_core"))

from atomvla_core.study.cells import (  # noqa: E402
    cells_from_metrics,
    claims_table,
    combine,
    comparison_table,
    load_cells,
    merge_cells,
    save_cells,
    study_table,
)
from atomvla_core.study.pipeline import CLAIM_PAIRS  # noqa: E402
from atomvla_core.eval.errors import EvalInputError  # noqa: E402
from atomvla_core.libero.summary import markdown_table  # noqa: E402
from atomvla_core.sim.expert_check import expert_table  # noqa: E402
from atomvla_core.study.reward_check import markdown_table as reward_check_table  # noqa: E402

CELLS = REPO / "results" / "generalisation" / "cells.json"
TABLES = REPO / "results" / "tables.json"
DOC = REPO / "docs" / "results.md"


def libero_results() -> list[tuple[str, dict]]:
    """(file name, document) of every committed LIBERO result."""
    return [(p.name, json.loads(p.read_text())) for p in sorted((REPO / "results" / "libero").glob("*.json"))]


def render_all(cells_path: Path, tables_path: Path) -> dict[str, str]:
    specs = json.loads(tables_path.read_text())
    out = {"libero": markdown_table(libero_results())}
    checks = sorted((REPO / "results" / "study" / "reward_check").glob("*.json"))
    if checks:  # the world model's reward against the sim, one row per task
        out["reward_check"] = reward_check_table([(p.stem, json.loads(p.read_text())) for p in checks])
    experts = sorted((REPO / "results" / "experts").glob("*.json"))  # later files (by name) win a cell
    if experts:
        out["experts"] = expert_table([r for p in experts for r in json.loads(p.read_text())["results"]])
    for name, t in specs.items():
        cells = load_cells(REPO / t["cells"] if "cells" in t else cells_path)
        rng = t.get("range", "test")
        kind = t.get("kind", "comparison")
        if kind == "study":  # the study's rows down, its tasks across, pooled, the paper's figure
            out[name] = study_table(cells, t["rows"], t["tasks"], t["setting"], rng, t.get("labels"), t.get("paper"))
        elif kind == "claims":  # every claim's pair that is measured, all tasks pooled
            pairs = [(f"{a} -> {b}", a, b) for a, b in CLAIM_PAIRS]
            out[name] = claims_table(cells, pairs, t["tasks"], t.get("settings", ("standard", "ge")), rng)
        else:
            out[name] = comparison_table(
                cells, t["task"], tuple(t["rows"]), t["settings"], t["title"], t.get("labels", {}), rng
            )
    return out


def _block(name: str) -> re.Pattern:
    # the body may be empty (a new block): it never runs past the next marker
    return re.compile(rf"<!-- table:{re.escape(name)} -->\n(?:((?:(?!<!-- /?table).)*?)\n)?<!-- /table -->", re.S)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", type=Path, default=CELLS)
    ap.add_argument("--tables", type=Path, default=TABLES)
    ap.add_argument("--doc", type=Path, default=DOC)
    sub = ap.add_subparsers(dest="cmd", required=True)
    add = sub.add_parser("add", help="add (or replace) the cells of eval sim reports")
    add.add_argument("runs", nargs="+", type=Path)
    add.add_argument("--row", required=True)
    add.add_argument("--setting", default=None, help="name the runs' one setting (several runs: combined)")
    add.add_argument("--checkpoint", default=None)
    for name in ("render", "check", "write"):
        sub.add_parser(name)
    a = ap.parse_args(argv)
    try:
        if a.cmd == "add":
            new = [
                c for r in a.runs for c in cells_from_metrics(r, a.row, a.checkpoint, a.setting, ge=a.setting is None)
            ]
            if a.setting is not None and len(new) > 1:
                new = [combine(new, a.setting)]
            save_cells(a.cells, merge_cells(load_cells(a.cells), new))
            for c in new:
                print(f"{c.row} {c.task} {c.setting}: {c.successes}/{c.n} on {c.range} seeds")
            return 0
        tables = render_all(a.cells, a.tables)
        if a.cmd == "render":
            for name, text in tables.items():
                print(f"<!-- table:{name} -->\n{text}\n<!-- /table -->\n")
            return 0
        doc = a.doc.read_text()
        stale = []
        for name, text in tables.items():
            m = _block(name).search(doc)
            if m is None:
                stale.append(f"{name}: no <!-- table:{name} --> block in {a.doc}")
            elif (m.group(1) or "") != text:
                stale.append(f"{name}: {a.doc} differs from the cells")
                doc = doc[: m.start()] + f"<!-- table:{name} -->\n{text}\n<!-- /table -->" + doc[m.end() :]
        if a.cmd == "write":
            a.doc.write_text(doc)
            print(f"wrote {len(tables)} tables into {a.doc}")
            return 0
        for line in stale:
            print(line, file=sys.stderr)
        return 1 if stale else 0
    except EvalInputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
