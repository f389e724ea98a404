"""eval/compare.py and `atomvla eval compare`: paired outcomes, exact McNemar."""

import json

import pytest
import scipy.stats
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.eval.compare import compare_outcomes, load_outcomes, mcnemar_exact
from atomvla_core.eval.errors import EvalInputError


@given(st.integers(0, 60), st.integers(0, 60))
def test_mcnemar_is_the_two_sided_binomial_test_on_the_discordant_pairs(b, c):
    p = mcnemar_exact(b, c)
    assert p == pytest.approx(mcnemar_exact(c, b))  # symmetric
    if b + c == 0:
        assert p == 1.0
    else:
        assert p == pytest.approx(scipy.stats.binomtest(b, b + c, 0.5).pvalue, rel=1e-9, abs=1e-12)


def test_mcnemar_known_values():
    assert mcnemar_exact(7, 4) == pytest.approx(0.5488, abs=1e-4)  # docs/results.md: stage 5 vs stage 3
    assert mcnemar_exact(10, 0) == pytest.approx(2 / 1024)
    assert mcnemar_exact(3, 3) == 1.0


def _metrics(path, outcomes):
    path.mkdir(parents=True)
    eps = [{"perturbation": p, "seed": s, "success": ok, "end_reason": ""} for (p, s), ok in outcomes.items()]
    (path / "metrics.json").write_text(json.dumps({"episodes": eps}))
    return path


def test_compare_pairs_by_perturbation_and_seed(tmp_path):
    a = {("none", 1000): True, ("none", 1001): True, ("height", 1000): False, ("height", 1001): True}
    b = {("none", 1000): True, ("none", 1001): False, ("height", 1000): True, ("height", 1001): True}
    b[("height", 1002)] = True  # only in b: left out, counted
    rows, unpaired = compare_outcomes(
        load_outcomes(_metrics(tmp_path / "a", a)),
        load_outcomes(_metrics(tmp_path / "b", b)),
        pooled=("height", "none"),
    )
    by = {r.name: r for r in rows}
    assert unpaired == 1
    assert (by["none"].pairs, by["none"].a_successes, by["none"].b_successes) == (2, 2, 1)
    assert (by["none"].only_a, by["none"].only_b) == (1, 0)
    assert (by["height"].only_a, by["height"].only_b) == (0, 1)
    assert by["all"].pairs == 4 and by["all"].p_value == 1.0
    assert by["height+none"].pairs == 4


def test_compare_refuses_runs_without_common_episodes_and_bad_files(tmp_path):
    a = _metrics(tmp_path / "a", {("none", 1000): True})
    b = _metrics(tmp_path / "b", {("none", 2000): True})
    with pytest.raises(EvalInputError, match="share no"):
        compare_outcomes(load_outcomes(a), load_outcomes(b))
    (tmp_path / "c").mkdir()
    (tmp_path / "c/metrics.json").write_text("{}")
    with pytest.raises(EvalInputError, match="not an evaluation"):
        load_outcomes(tmp_path / "c")
    with pytest.raises(EvalInputError, match="not found"):
        load_outcomes(tmp_path / "missing")


def test_eval_compare_cli_prints_the_table(tmp_path):
    outcomes = {("distractor", s): s % 2 == 0 for s in range(1000, 1010)}
    a = _metrics(tmp_path / "a", outcomes)
    b = _metrics(tmp_path / "b", {k: True for k in outcomes})
    r = CliRunner().invoke(
        app,
        [
            "eval",
            "compare",
            str(a),
            str(b),
            "--label-a",
            "old",
            "--label-b",
            "new",
            "--json",
            str(tmp_path / "rows.json"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "| distractor | 5/10 = 50 %" in r.output and "10/10 = 100 %" in r.output and "0 / 5" in r.output
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert rows[0]["p_mcnemar"] == pytest.approx(2 / 32)
    r = CliRunner().invoke(app, ["eval", "compare", str(a), str(tmp_path / "nope")])
    assert r.exit_code != 0 and "not found" in str(r.exception)  # UserError: main() prints it, exit 2
