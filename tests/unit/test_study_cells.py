"""Result cells and the tables of docs/results.md: hand-worked statistics, the seed clustering of GE
cells, and the committed tables against the committed per-episode records."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.study.cells import (
    Cell,
    cells_from_metrics,
    claims_table,
    combine,
    paired_test,
    paired_units,
    pool_tasks,
    seed_bootstrap,
    sign_flip_p,
    study_table,
)
from atomvla_core.eval.errors import EvalInputError

REPO = Path(__file__).resolve().parents[2]


def test_wilson_and_mcnemar_match_hand_worked_values():
    c = Cell("r", "ck", "t", "height", list(range(5000, 5020)), [1] * 18 + [0] * 2)
    assert c.range == "test" and (c.n, c.successes) == (20, 18)
    assert c.wilson95 == [0.699, 0.9721]  # 18/20: 69.9-97.2 % (z = 1.96)
    a = Cell("a", "ck", "t", "height", list(range(1000, 1010)), [0] * 10)
    b = Cell("b", "ck", "t", "height", list(range(1000, 1010)), [1] * 8 + [0] * 2)
    t = paired_test(a, b)
    # 0 vs 8 discordant: 2 * (1/2)^8 = 0.0078125
    assert (t.only_a, t.only_b, t.method) == (0, 8, "mcnemar") and t.p == pytest.approx(2 / 256)


def test_sign_flip_is_exact_on_a_small_case():
    # 3 seeds each +1: of the 8 sign patterns, |sum| >= 3 for +++ and ---
    assert sign_flip_p(np.array([1, 1, 1])) == pytest.approx(2 / 8)
    # +4, +4 on two seeds (the test wordings of docs/results.md): 2 of 4 patterns reach |8|
    assert sign_flip_p(np.array([4, 0, 4, 0])) == pytest.approx(0.5)
    assert sign_flip_p(np.zeros(5)) == 1.0


def _ge(row: str, per_seed: dict[int, list[int]]) -> Cell:
    seeds = [s for s, v in per_seed.items() for _ in v]
    return Cell(row, "ck", "t", "ge", seeds, [o for v in per_seed.values() for o in v])


def test_a_ge_cell_is_clustered_by_seed():
    # 20 seeds, each all-success or all-failure across its 4 perturbations: 80 episodes but 20
    # independent layouts, so the interval must be about as wide as Wilson's on 20, not on 80
    per = {5000 + i: [int(i < 10)] * 4 for i in range(20)}
    c = _ge("r", per)
    lo, hi = c.interval95()
    wide = hi - lo
    assert wide > 0.35  # Wilson on 80 episodes at 50 % would be ~0.21 wide
    assert seed_bootstrap({1: [1, 1], 2: [1]}) == (1.0, 1.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=2, max_size=12))
def test_paired_ge_counts_and_symmetry(pairs):
    """only-A/only-B count episodes; swapping the rows swaps them and keeps p."""
    a = _ge("a", {1000 + i: [1] * x + [0] * (4 - x) for i, (x, _) in enumerate(pairs)})
    b = _ge("b", {1000 + i: [1] * y + [0] * (4 - y) for i, (_, y) in enumerate(pairs)})
    t, u = paired_test(a, b), paired_test(b, a)
    assert (t.only_a, t.only_b) == (u.only_b, u.only_a) and t.p == pytest.approx(u.p)
    assert t.method == "sign-flip" and 0 < t.p <= 1


def test_pooling_tasks_keys_layouts_by_task_and_seed():
    # the same seeds on two tasks are two scenes: 2 x 10 layouts, one episode each, so McNemar over 20
    seeds = list(range(5000, 5010))
    a = [Cell("a", "ck", t, "standard", seeds, [0] * 10) for t in ("t1", "t2")]
    b = [Cell("b", "ck", t, "standard", seeds, [1] * 5 + [0] * 5) for t in ("t1", "t2")]
    pa, pb = pool_tasks(a), pool_tasks(b)
    assert len(pa) == 20 and pa[("t2", 5003)] == [0] and pb[("t1", 5004)] == [1]
    t = paired_units(pa, pb)
    assert (t.only_a, t.only_b, t.method) == (0, 10, "mcnemar") and t.p == pytest.approx(2 / 1024)
    with pytest.raises(EvalInputError, match="two cells of task t1"):
        pool_tasks([a[0], a[0]])


def test_study_and_claims_tables_from_hand_made_cells():
    seeds = list(range(5000, 5004))
    cells = [
        Cell("R2", "ck", "t1", "standard", seeds, [1, 0, 0, 0]),
        Cell("R2", "ck", "t2", "standard", seeds, [0, 0, 0, 0]),
        Cell("R3", "ck", "t1", "standard", seeds, [1, 1, 1, 0]),
        Cell("R3", "ck", "t2", "standard", seeds, [1, 1, 0, 0]),
        Cell("R4", "ck", "t1", "standard", seeds, [1, 1, 1, 1]),  # t2 not measured yet
    ]
    table = study_table(cells, ["R2", "R3", "R4", "R5"], ["t1", "t2"], "standard", paper={"R3": "66.7"})
    lines = table.splitlines()
    assert lines[0] == "| row | t1 | t2 | all tasks | paper |"
    assert lines[2].startswith("| R2 | 1/4 = 25 % | 0/4 = 0 % | 1/8 = 12.5 % (")
    assert lines[3].startswith("| R3 | 3/4 = 75 % | 2/4 = 50 % | 5/8 = 62.5 % (") and lines[3].endswith(" 66.7 |")
    assert lines[4] == "| R4 | 4/4 = 100 % | - | - |  |"  # no pool over a task not measured
    assert len(lines) == 5  # R5 has no cell: left out
    claims = claims_table(cells, [("subtask", "R2", "R3"), ("grpo", "R3", "R4")], ["t1", "t2"], ("standard",))
    rows = claims.splitlines()[2:]
    # R2 -> R3: R3 alone wins 4 layouts, R2 alone none: p = 2 / 16; R3 -> R4 lacks t2, so it is left out
    assert rows == ["| subtask | ST | 1/8 = 12.5 % | 5/8 = 62.5 % | 0 / 4 | 0.12 (mcnemar) |"]
    assert claims_table(cells, [("grpo", "R3", "R4")], ["t1", "t2"], ("standard",)).startswith("No claim's pair")


def test_cells_from_an_eval_report_and_combining_wordings(tmp_path):
    eps = [
        {"perturbation": p, "seed": s, "success": (s + i) % 2 == 0}
        for i, p in enumerate(("none", "position", "distractor", "height", "paraphrase"))
        for s in (1000, 1001, 1002)
    ]
    (tmp_path / "metrics.json").write_text(json.dumps({"checkpoint": "ck", "config": {"task": "t"}, "episodes": eps}))
    cells = {c.setting: c for c in cells_from_metrics(tmp_path, "row")}
    assert set(cells) == {"standard", "position", "distractor", "height", "paraphrase", "ge"}
    assert cells["standard"].outcomes == [1, 0, 1] and cells["ge"].n == 12 and cells["ge"].range == "development"
    both = combine([cells["standard"], cells["height"]], "wordings")
    assert both.n == 6 and set(both.per_seed()) == {1000, 1001, 1002}
    with pytest.raises(EvalInputError, match="share no seeds"):
        paired_test(cells["standard"], Cell("x", "ck", "t", "standard", [5000], [1]))


def test_the_committed_tables_are_the_committed_cells():
    run = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "results_tables.py"), "check"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr


def test_writing_a_new_empty_table_block_leaves_the_next_block_alone(tmp_path):
    """A block just added is empty; filling it must not swallow the blocks after it."""
    spec = {"a": {"kind": "study", "cells": str(tmp_path / "cells.json"), "range": "test", "setting": "standard"}}
    spec["a"].update(tasks=["t1"], rows=["R3"])
    spec["b"] = {**spec["a"], "setting": "ge"}
    seeds = list(range(5000, 5002))
    cells = [Cell("R3", "ck", "t1", "standard", seeds, [1, 0]), Cell("R3", "ck", "t1", "ge", seeds * 4, [1] * 8)]
    (tmp_path / "cells.json").write_text(json.dumps([c.__dict__ for c in cells]))
    (tmp_path / "tables.json").write_text(json.dumps(spec))
    doc = tmp_path / "doc.md"
    doc.write_text("x\n<!-- table:a -->\n<!-- /table -->\nmiddle\n<!-- table:b -->\nold\n<!-- /table -->\nend\n")
    script = [sys.executable, str(REPO / "scripts" / "results_tables.py"), "--tables", str(tmp_path / "tables.json")]
    write = subprocess.run([*script, "--doc", str(doc), "write"], capture_output=True, text=True, check=False)
    assert write.returncode == 0, write.stderr
    text = doc.read_text()
    assert text.count("<!-- table:") == 2 and text.count("<!-- /table -->") == 2
    assert "\nmiddle\n" in text and text.endswith("<!-- /table -->\nend\n") and "old" not in text
    assert "| R3 | 1/2 = 50 % | 1/2 = 50 % (" in text and "| R3 | 8/8 = 100 % | 8/8 = 100 % (" in text
    again = subprocess.run([*script, "--doc", str(doc), "write"], capture_output=True, text=True, check=False)
    assert again.returncode == 0 and doc.read_text() == text  # a filled block is found and kept as it is
