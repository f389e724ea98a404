"""`atomvla study run` end to end on a tiny study: demos of two tasks (one a drawer), export, two
SFT rows trained for a few steps, a world model and a GRPO row from one of them, each row evaluated
on the same seeds, cells and report; a rerun redoes nothing, and a finished step whose command the
config changes is refused."""

from __future__ import annotations

import json

import pytest
import yaml
from typer.testing import CliRunner

from atomvla_core.cli import app

pytestmark = pytest.mark.slow

TINY = {
    "tasks": ["cube_to_bowl", "open_drawer"],
    "demos": {
        "seed": 0,
        "per_task": {"none": 2},
        "image_size": "64x36",
        "cameras": ["head", "wrist_left", "wrist_right"],
    },
    "train": {"config": "tiny", "steps": 2, "batch_size": 2, "save_every": 1, "nproc": 1},
    "world_model": {"config": "tiny", "steps": 2, "batch_size": 4},
    "reward_check": {"episodes": 1, "seed": 2000, "k": 2},
    "grpo": {"steps": 1, "states_per_step": 1, "candidates": 2, "state_stride": 50, "flow_steps": 2},
    "rows": {
        "R2": {"input_mode": "instruction"},
        "R3": {"input_mode": "instruction_subtask"},
        "R5": {"grpo_from": "R3", "lambda_goal": 0.0},
    },
    "eval": {"dev_seed": 1000, "st_episodes": 1, "ge_seeds": 1, "envs": 1, "workers": 1, "max_duration": 1.0},
}


def _said(res) -> str:
    return res.output + (str(res.exception) if res.exception else "")


def _run(cfg_path, out, *extra):
    return CliRunner().invoke(app, ["study", "run", "--config", str(cfg_path), "--out", str(out), *extra])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    cfg = d / "study.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    res = _run(cfg, d / "out", "--range", "development")
    assert res.exit_code == 0, _said(res)
    return cfg, d / "out", res.output


def test_every_row_task_and_setting_has_a_cell_on_the_same_seeds(study):
    _, out, output = study
    cells = json.loads((out / "cells.json").read_text())
    keys = {(c["row"], c["task"], c["setting"]) for c in cells}
    for row in ("R2", "R3", "R5"):
        for task in ("cube_to_bowl", "open_drawer"):
            for setting in ("standard", "position", "distractor", "height", "paraphrase", "ge"):
                assert (row, task, setting) in keys
    by = {(c["row"], c["task"], c["setting"]): c for c in cells}
    for task in ("cube_to_bowl", "open_drawer"):  # paired: the rows saw the same layouts
        assert by[("R2", task, "ge")]["seeds"] == by[("R3", task, "ge")]["seeds"] == [1000] * 4
        assert by[("R5", task, "ge")]["seeds"] == [1000] * 4
        assert by[("R2", task, "standard")]["range"] == "development"
    report = (out / "report.md").read_text()
    assert "## development: ge" in report and "| R3 |" in report and "train/R2" in report
    # the claims' pairs the rows make (R2 -> R3 the subtask), pooled over both tasks: 2 layouts in ST
    assert "## development: the claims' pairs, all tasks pooled" in report
    assert "| R2 -> R3 | ST | " in report and "| R2 -> R3 | GE | " in report
    assert [ln for ln in report.splitlines() if ln.startswith("| R2 -> R3 | ST |")][0].count("/2 = ") == 2
    # the demos: two per task, named by task and seed, each with the expert's subtasks
    demos = sorted(p.name for p in (out / "demos").glob("*.mcap"))
    assert demos == [f"{t}_seed000{s}.mcap" for t in ("cube_to_bowl", "open_drawer") for s in (0, 1)]
    sidecar = json.loads((out / "demos" / "open_drawer_seed0000.subtasks.json").read_text())
    assert [s["instruction"] for s in sidecar["tasks"]] == ["Move arm to the drawer handle", "Open the drawer"]


def test_a_grpo_row_starts_from_its_sft_row_against_the_world_model_it_names(study):
    _, out, output = study
    order = [line.split(":")[0].removeprefix("[study] ") for line in output.splitlines() if ": running" in line]
    assert order.index("train/R3") < order.index("world_model/h10") < order.index("grpo/R5")
    key = json.loads((out / "steps" / "grpo__R5.json").read_text())["key"]
    assert f"--init {out / 'rows' / 'R3'}" in key and f"--world-model {out / 'world_model' / 'h10'}" in key
    assert "--lambda-goal 0.0" in key  # the row's reward: E_sub + D
    meta = json.loads((out / "rows" / "R5" / "config.json").read_text())
    roles = {a["role"] for a in meta["training_data"]["ancestors"]}
    assert len(roles) >= 2, meta["training_data"]["ancestors"]  # the SFT policy and the world model
    # the world model's reward against the sim, per task, in the report with the figures
    for task in ("cube_to_bowl", "open_drawer"):
        check = json.loads((out / "reward_check" / "h10" / f"{task}.json").read_text())
        assert check["world_model"] == str(out / "world_model" / "h10") and len(check["states"]) == 3
        assert (out / "figures" / f"reward_vs_sim_h10_{task}.png").stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert "## The reward against the sim" in report and "| h10 / open_drawer |" in report
    assert "![GRPO reward, KL and term spreads](figures/grpo.png)" in report
    assert (out / "figures" / "success_development.png").stat().st_size > 1000
    recs = [json.loads(line) for line in (out / "rows" / "R5" / "metrics.jsonl").read_text().splitlines()]
    assert recs and {"reward_mean", "kl", "e_sub", "deviation", "e_sub_group_std", "deviation_group_std"} <= set(
        recs[-1]
    )


def test_the_rows_differ_only_in_their_options(study):
    _, out, _ = study
    r2 = json.loads((out / "steps" / "train__R2.json").read_text())["key"]
    r3 = json.loads((out / "steps" / "train__R3.json").read_text())["key"]
    assert r2.endswith("--input-mode instruction") and r3.endswith("--input-mode instruction_subtask")
    assert r2.replace("/R2", "/R3") + "_subtask" == r3


def test_a_rerun_skips_everything_and_a_changed_step_is_refused(study):
    cfg, out, _ = study
    res = _run(cfg, out, "--range", "development")
    assert res.exit_code == 0, _said(res)
    ran = [line for line in res.output.splitlines() if ": running" in line]
    assert ran == ["[study] report: running"], ran
    assert "collect/open_drawer/none: done before, skipped" in res.output
    changed = dict(TINY, train={**TINY["train"], "steps": 3})
    cfg.write_text(yaml.safe_dump(changed))
    res = _run(cfg, out, "--range", "development")
    assert res.exit_code != 0 and "train/R2" in _said(res) and "remove their records" in _said(res)


def test_bad_configs_say_what_is_wrong(tmp_path):
    cfg = tmp_path / "bad.yaml"
    for bad, msg in (
        (dict(TINY, tasks=["cube_to_bowl", "fold_laundry"]), "unknown sim task 'fold_laundry'"),
        (dict(TINY, demos={"seed": 990, "per_task": {"none": 20}}), "leave the training range"),
        (dict(TINY, rows={"R9": {"learning_rate": 1}}), "unknown options"),
        (dict(TINY, rows={"R4": {"grpo_from": "R9"}}), "grpo_from 'R9' must be an SFT row"),
        (dict(TINY, rows={"R3": {}, "R4": {"grpo_from": "R3", "input_mode": "instruction"}}), "unknown options"),
        ({k: v for k, v in TINY.items() if k != "world_model"}, "give a world_model: section"),
        (dict(TINY, grpo={"temperature": 1.0}), "grpo: unknown options ['temperature']"),
        (dict(TINY, reward_check={"episodes": 5, "seed": 5000}), "reward_check: seeds 5000..5004 must lie in"),
        (dict(TINY, eval={**TINY["eval"], "seed": 10}), "must lie in the test range"),
        (dict(TINY, eval={**TINY["eval"], "dev_seed": 5000}), "must lie in 1000-4999"),
    ):
        cfg.write_text(yaml.safe_dump(bad))
        res = _run(cfg, tmp_path / "out", "--dry-run")
        assert res.exit_code != 0 and msg in _said(res), _said(res)
    cfg.write_text(yaml.safe_dump(TINY))
    res = _run(cfg, tmp_path / "out", "--rows", "R7")
    assert res.exit_code != 0 and "rows ['R7'] are not in" in _said(res)
