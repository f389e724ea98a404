"""`eval sim` refuses to evaluate on layout seeds the checkpoint trained on (unless
--allow-train-seeds) and warns about seeds below the held-out range."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from atomvla_core.eval.errors import EvalInputError
from atomvla_core.eval.train_seeds import check_eval_seeds, format_seeds

TRAINED = {"task": "cube_to_bowl", "seeds": list(range(0, 20)) + [1005], "perturbations": ["none"], "episodes": 21}


def test_format_seeds_collapses_runs():
    assert format_seeds([7, 0, 1, 2, 5, 8]) == "0-2, 5, 7-8"


def test_overlap_is_refused_naming_the_seeds_and_the_flag():
    with pytest.raises(EvalInputError) as e:
        check_eval_seeds(TRAINED, range(1000, 1010), checkpoint="ck")
    msg = str(e.value)
    assert "1005" in msg and "1000-1009" in msg and "--allow-train-seeds" in msg and "ck" in msg
    assert "1004" not in msg.split("(")[1]  # only the overlapping seed is listed as trained on


def test_allowed_overlap_and_low_seeds_are_warnings():
    w = check_eval_seeds(TRAINED, range(18, 22), allow_train_seeds=True)
    assert any("below 1000" in x for x in w) and any("18-19" in x and "--allow-train-seeds" in x for x in w)
    assert check_eval_seeds(TRAINED, range(1010, 1030)) == []  # held out and untouched: silent


def test_teleop_only_data_cannot_refuse_but_an_unrecorded_checkpoint_is_refused_unless_allowed():
    assert check_eval_seeds({"episodes": 3, "sources": ["teleop"]}, range(1000, 1003)) == []
    with pytest.raises(EvalInputError, match="records no training data.*--allow-train-seeds"):
        check_eval_seeds(None, range(1000, 1003))
    w = check_eval_seeds(None, range(1000, 1003), allow_train_seeds=True)
    assert len(w) == 1 and "records no training data" in w[0]


def test_an_ancestors_seeds_are_refused_too():
    from atomvla_core.data.provenance import with_lineage

    sft = {"episodes": 4, "seeds": [0, 1, 2, 3]}
    wm = {"episodes": 2, "seeds": [1200, 1201]}  # a world model trained on layouts in the dev range
    grpo = with_lineage(
        with_lineage({"episodes": 2, "seeds": [5]}, sft, "ck/sft", "grpo --init"), wm, "wm", "grpo --world-model"
    )
    assert grpo["lineage_seeds"] == [0, 1, 2, 3, 5, 1200, 1201]
    assert [a["role"] for a in grpo["ancestors"]] == ["grpo --init", "grpo --world-model"]
    with pytest.raises(EvalInputError, match="1200-1201"):
        check_eval_seeds(grpo, range(1195, 1205))
    assert check_eval_seeds(grpo, range(1300, 1310)) == []
    # a chain: the grandchild still knows the grandparent's seeds, and an unrecorded ancestor is named
    child = with_lineage({"episodes": 1, "seeds": [9]}, grpo, "ck/grpo", "sft --init")
    assert {0, 1200, 9} <= set(child["lineage_seeds"]) and len(child["ancestors"]) == 3
    # the pools a warm start saw through its ancestor are listed with it
    warm = with_lineage(
        {"seeds": [7], "perturbations": ["none"]}, {"seeds": [3], "perturbations": ["train_height"]}, "a", "sft --init"
    )
    assert warm["perturbations"] == ["none"] and warm["ancestors"][0]["perturbations"] == ["train_height"]
    orphan = with_lineage({"episodes": 1}, None, "old/ck", "sft --init")
    assert orphan["ancestors"] == [{"path": "old/ck", "role": "sft --init", "recorded": False}]


@pytest.fixture(scope="module")
def seeded_checkpoint(tmp_path_factory):
    import torch

    from atomvla_core.model.checkpoint import save_policy
    from atomvla_core.model.config import get_policy_config
    from atomvla_core.model.policy import AtomVLAPolicy

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny"
    save_policy(AtomVLAPolicy.build(get_policy_config("tiny")), path, metadata={"training_data": TRAINED})
    return path


def test_eval_sim_cli_refuses_then_allows_with_the_flag(tmp_path, seeded_checkpoint):
    import torch

    from atomvla_core.cli import UserError, app

    base = [
        "eval",
        "sim",
        "--checkpoint",
        str(seeded_checkpoint),
        "--episodes",
        "1",
        "--max-duration",
        "0.2",
        "--camera-size",
        "32x24",
        "--inference-delay",
        "0.05",
        "--threads",
        "1",
    ]
    with pytest.raises(UserError, match=r"19.*--allow-train-seeds"):
        CliRunner().invoke(app, [*base, "--seed", "19", "--out", str(tmp_path / "a")], catch_exceptions=False)
    assert not (tmp_path / "a").exists()  # refused before anything was written
    n = torch.get_num_threads()
    try:
        r = CliRunner().invoke(app, [*base, "--seed", "19", "--allow-train-seeds", "--out", str(tmp_path / "b")])
    finally:
        torch.set_num_threads(n)
    assert r.exit_code == 0, r.output
    assert "--allow-train-seeds" in r.output
    doc = json.loads((tmp_path / "b/metrics.json").read_text())
    assert any("19" in w and "evaluating anyway" in w for w in doc["warnings"])


def test_eval_sim_policy_options_are_checked():
    from atomvla_core.eval.policies import sim_policy
    from atomvla_core.eval.sim_eval import SimEvalConfig

    cfg = SimEvalConfig(seed=1000, episodes=2)
    with pytest.raises(EvalInputError, match="--policy 'vla'"):
        sim_policy("vla", None, cfg)
    with pytest.raises(EvalInputError, match="needs --checkpoint"):
        sim_policy("privileged", None, cfg)
    # --policy checkpoint without --checkpoint evaluates the project's demo checkpoint
    _, label, _ = sim_policy("checkpoint", None, cfg)
    assert label.endswith("checkpoints/demo")
    with pytest.raises(EvalInputError, match="takes no --checkpoint"):
        sim_policy("oracle", "x", cfg)
    pol, label, warnings = sim_policy("oracle", None, cfg, oracle_chunk_size=4)
    assert label == "oracle" and pol.chunk_size == 4 and warnings == []


def test_eval_ros_cli_refuses_training_seeds_before_starting_any_node(tmp_path, seeded_checkpoint):
    from atomvla_core.cli import UserError, app

    with pytest.raises(UserError, match=r"19.*--allow-train-seeds"):
        CliRunner().invoke(
            app,
            [
                "eval",
                "ros",
                "--checkpoint",
                str(seeded_checkpoint),
                "--episodes",
                "2",
                "--seed",
                "18",
                "--out",
                str(tmp_path / "r"),
            ],
            catch_exceptions=False,
        )
    assert not (tmp_path / "r").exists()
