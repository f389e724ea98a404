"""The study pipeline's plan (atomvla_core/study/pipeline.py) without running it: seeds, the shared
training budget, resumption of an interrupted training step."""

from __future__ import annotations

from pathlib import Path

from atomvla_core.study.pipeline import _train_argv, load_study_config, plan_steps
from atomvla_core.model.checkpoint import TRAIN_STATE_DIR

REPO = Path(__file__).resolve().parents[2]


def _flag(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1]


def test_the_committed_config_plans_disjoint_training_seeds_and_one_budget(tmp_path):
    cfg = load_study_config(REPO / "configs" / "study.yaml")
    steps = plan_steps(cfg, tmp_path, list(cfg.rows), list(cfg.tasks))
    collects = [s for s in steps if s.name.startswith("collect/")]
    assert len(collects) == len(cfg.tasks) * len(cfg.demos)
    for task in cfg.tasks:
        blocks = sorted(
            (int(_flag(s.argv, "--seed")), int(_flag(s.argv, "--episodes"))) for s in collects if f"/{task}/" in s.name
        )
        assert sum(n for _, n in blocks) == 100  # the paper's 100 demos a task
        for (s0, n0), (s1, _) in zip(blocks, blocks[1:], strict=False):
            assert s0 + n0 <= s1  # file names are <task>_seed<S>: overlapping blocks would overwrite
        assert blocks[-1][0] + blocks[-1][1] <= 1000
    trains = {s.name: s for s in steps if s.name.startswith("train/")}
    assert set(trains) == {f"train/{r}" for r in cfg.rows if not cfg.is_grpo(r)}
    budgets = set()
    for s in trains.values():
        argv = s.argv
        if cfg.is_peer(s.name.split("/")[1]):  # lerobot-train: tests/unit/test_study_peer.py
            continue
        assert "torch.distributed.run" in argv and _flag(argv, "--nproc_per_node") == "2"
        assert int(_flag(argv, "--batch-size")) * 2 == cfg.train["batch_size"]  # the global batch
        budgets.add((_flag(argv, "--steps"), _flag(argv, "--lr"), _flag(argv, "--dataset")))
    assert len(budgets) == 1
    evals = [s for s in steps if s.name.startswith("eval/")]
    assert len(evals) == len(cfg.rows) * len(cfg.tasks) * 2
    assert {_flag(s.argv, "--seed") for s in evals} == {"5000"}
    dev = [s for s in plan_steps(cfg, tmp_path, list(cfg.rows), list(cfg.tasks), "development") if "eval/" in s.name]
    assert {_flag(s.argv, "--seed") for s in dev} == {"1000"} and all("/development/" in s.name for s in dev)
    assert {_flag(s.argv, "--inference-delay") for s in evals} == {"0.05"}


def test_an_interrupted_training_resumes_with_the_saved_model_options(tmp_path):
    out = tmp_path / "rows" / "R3"
    argv = ["python", "-m", "atomvla_core.cli", "train", "sft", "--out", str(out), "--input-mode", "instruction"]
    argv += ["--chunk-size", "4", "--steps", "10"]
    assert _train_argv(argv) == [*argv, "--overwrite"]  # nothing saved yet: a fresh start
    (out / TRAIN_STATE_DIR).mkdir(parents=True)  # what train sft's --save-every leaves
    resumed = _train_argv(argv)
    assert resumed[-1] == "--resume" and "--input-mode" not in resumed and "--chunk-size" not in resumed
    assert _flag(resumed, "--steps") == "10" and _flag(resumed, "--out") == str(out)


def test_only_runs_the_chosen_kinds_of_step(tmp_path):
    import pytest

    from atomvla_core.study.pipeline import StudyError, run_study

    cfg = load_study_config(REPO / "configs" / "study.yaml")
    said: list[str] = []
    states = run_study(cfg, tmp_path, rows=["R3"], dry_run=True, only=["collect", "export"], echo=said.append)
    names = [n for n, _ in states]
    assert names[-1] == "export" and all(n.startswith("collect/") for n in names[:-1])
    assert len(names) == len(cfg.tasks) * len(cfg.demos) + 1 and all("would run" in s for s in said)
    with pytest.raises(StudyError, match="choose among"):
        run_study(cfg, tmp_path, dry_run=True, only=["training"], echo=said.append)


def test_grpo_rows_share_one_world_model_and_budget_and_differ_in_their_reward(tmp_path):
    cfg = load_study_config(REPO / "configs" / "study.yaml")
    grpo_rows = [r for r in cfg.rows if cfg.is_grpo(r) and not cfg.sim_reward(r)]
    assert {"R4", "R5", "R6"} <= set(grpo_rows)
    steps = plan_steps(cfg, tmp_path, grpo_rows, list(cfg.tasks))
    names = [s.name for s in steps]
    # only what the GRPO rows need: their SFT row, one world model of its chunk size, then GRPO
    assert [n for n in names if n.startswith(("train/", "world_model/"))] == ["train/R3", "world_model/h10"]
    checks = [n for n in names if n.startswith("reward_check/")]  # part 5: the world model against the sim
    assert checks == [f"reward_check/h10/{t}" for t in cfg.tasks]
    assert names.index("world_model/h10") < names.index(checks[0]) and names.index(checks[-1]) < names.index("grpo/R4")
    rc = steps[names.index(checks[0])].argv
    assert 1000 <= int(_flag(rc, "--seed")) < 5000 and _flag(rc, "--world-model") == str(
        tmp_path / "world_model" / "h10"
    )
    wm = steps[names.index("world_model/h10")].argv
    assert _flag(wm, "--horizon") == "10" and _flag(wm, "--dataset") == str(tmp_path / "dataset")
    grpo = {n: steps[names.index(n)].argv for n in names if n.startswith("grpo/")}
    assert set(grpo) == {f"grpo/{r}" for r in grpo_rows}
    for argv in grpo.values():
        assert _flag(argv, "--init") == str(tmp_path / "rows" / "R3")
        assert _flag(argv, "--world-model") == str(tmp_path / "world_model" / "h10")
        assert _flag(argv, "--latent-cache") == _flag(wm, "--cache-dir")  # encoded once
    budgets = {(_flag(a, "--steps"), _flag(a, "--candidates"), _flag(a, "--state-stride")) for a in grpo.values()}
    assert len(budgets) == 1
    weights = {
        n: tuple(a[a.index(f) + 1] if f in a else "default" for f in ("--lambda-sub", "--lambda-goal"))
        for n, a in grpo.items()
    }
    assert weights["grpo/R4"] == ("default", "default")
    assert weights["grpo/R5"] == ("default", "0.0") and weights["grpo/R6"] == ("0.0", "default")
    assert max(names.index(n) for n in grpo) < min(i for i, n in enumerate(names) if n.startswith("eval/"))


def test_a_grpo_row_from_a_chunk_row_gets_a_world_model_of_that_horizon(tmp_path):
    import yaml

    doc = yaml.safe_load((REPO / "configs" / "study.yaml").read_text())
    doc["rows"]["R4_chunk4"] = {"grpo_from": "R3_chunk4"}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(doc))
    cfg = load_study_config(path)
    assert cfg.chunk_size("R4_chunk4") == 4 and cfg.chunk_size("R4") == 10
    names = [s.name for s in plan_steps(cfg, tmp_path, ["R4", "R4_chunk4"], ["cube_to_bowl"])]
    assert [n for n in names if n.startswith("world_model/")] == ["world_model/h4", "world_model/h10"]


def test_an_interrupted_world_model_or_grpo_resumes_and_a_fresh_one_just_starts(tmp_path):
    out = tmp_path / "rows" / "R4"
    argv = ["python", "-m", "atomvla_core.cli", "train", "grpo", "--out", str(out), "--steps", "5"]
    assert _train_argv(argv) == argv  # nothing to overwrite-guard: grpo writes its folder
    (out / TRAIN_STATE_DIR).mkdir(parents=True)
    assert _train_argv(argv) == [*argv, "--resume"]


def test_the_sim_reward_row_needs_no_world_model(tmp_path):
    cfg = load_study_config(REPO / "configs" / "study.yaml")
    assert cfg.sim_reward("R7") and not cfg.sim_reward("R4") and not cfg.sim_reward("R3")
    steps = plan_steps(cfg, tmp_path, ["R7"], ["cube_to_bowl"])
    names = [s.name for s in steps]
    assert not any(n.startswith("world_model/") for n in names) and "train/R3" in names
    argv = steps[names.index("grpo/R7")].argv
    assert _flag(argv, "--reward") == "sim" and "--world-model" not in argv and "--latent-cache" not in argv
