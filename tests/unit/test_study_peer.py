"""The study's peer row R0 (study/peer.py) without LeRobot: what `lerobot-train` is asked for, how an
interrupted one resumes, how the row's evaluation is served, and the config's checks. The served
round trip itself, with LeRobot's own ACT, is tests/integration/test_study_peer_served.py."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from atomvla_core.study.peer import LAST, PeerError, peer_python, resume_lerobot_train, serve_and_eval
from atomvla_core.study.pipeline import StudyError, load_study_config, plan_steps

REPO = Path(__file__).resolve().parents[2]


def _flags(argv: list[str]) -> dict[str, str]:
    return dict(a[2:].split("=", 1) for a in argv if a.startswith("--") and "=" in a)


def test_the_committed_peer_row_trains_act_on_the_study_demos_with_the_same_budget(tmp_path):
    cfg = load_study_config(REPO / "configs" / "study.yaml")
    steps = plan_steps(cfg, tmp_path, list(cfg.rows), list(cfg.tasks))
    names = [s.name for s in steps]
    export = next(s for s in steps if s.name == "export/160x96")
    assert "--image-size" in export.argv and export.argv[export.argv.index("--image-size") + 1] == "160x96"
    assert export.argv[export.argv.index("--out") + 1] == str(tmp_path / "dataset_160x96")
    r0 = next(s for s in steps if s.name == "train/R0")
    f = _flags(r0.argv)
    assert r0.argv[1:3] == ["-m", "lerobot.scripts.lerobot_train"]
    assert f["policy.type"] == "act" and f["policy.pretrained_backbone_weights"] == "null"  # no downloads
    assert f["dataset.root"] == str(tmp_path / "dataset_160x96") and f["output_dir"] == str(tmp_path / "rows" / "R0")
    assert (int(f["steps"]), int(f["batch_size"])) == (cfg.train["steps"], cfg.train["batch_size"])  # one budget
    assert f["policy.chunk_size"] == f["policy.n_action_steps"] == str(cfg.chunk_size("R3"))  # the rows' chunk
    # the order: our SFT rows train first, the export the peer reads comes before it
    assert names.index("export/160x96") < names.index("train/R0")
    assert all(names.index(f"train/{r}") < names.index("train/R0") for r in ("R1", "R2", "R3"))
    evals = [s for s in steps if s.name.startswith("eval/test/R0/")]
    assert len(evals) == 2 * len(cfg.tasks)
    for s in evals:
        i = s.argv.index("serve-eval")
        assert s.argv[i + 1 : i + 5] == [
            "--python",
            ".venv/lerobot/bin/python",
            "--checkpoint",
            str(tmp_path / "rows" / "R0" / LAST),
        ]
        assert "--seed" in s.argv and s.argv[s.argv.index("--seed") + 1] == "5000"  # the same seeds as every row
        assert "--checkpoint" not in s.argv[s.argv.index("--") :]


def test_an_interrupted_lerobot_train_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "rows" / "R0"
    argv = [".venv/lerobot/bin/python", "-m", "lerobot.scripts.lerobot_train", "--steps=10", f"--output_dir={out}"]
    (out / "logs").mkdir(parents=True)  # an unfinished start: lerobot-train refuses an existing folder
    fresh = resume_lerobot_train(argv)
    assert fresh[1:] == argv[1:] and Path(fresh[0]).is_absolute() and not out.exists()
    (out / LAST).mkdir(parents=True)
    (out / LAST / "train_config.json").write_text("{}")
    resumed = resume_lerobot_train(argv)
    assert resumed[1:] == [
        "-m",
        "lerobot.scripts.lerobot_train",
        f"--config_path={out / LAST / 'train_config.json'}",
        "--resume=true",
    ]
    assert (out / LAST).is_dir()  # what it resumes from is kept


def test_a_missing_peer_venv_or_checkpoint_is_named(tmp_path):
    with pytest.raises(PeerError, match="make lerobot-venv"):
        peer_python({"python": str(tmp_path / "nope" / "python")})
    with pytest.raises(PeerError, match="no config.json"):
        serve_and_eval("python", tmp_path, ["--task", "cube_to_bowl"])


@pytest.mark.parametrize(
    "rows,match",
    [
        ({"R0": {"peer": "openvla"}}, "known peers"),
        ({"R0": {"peer": "lerobot_act", "chunk_size": 4}}, "unknown options"),
        ({"R0": {"peer": "lerobot_act"}, "R4": {"grpo_from": "R0"}}, "must be an SFT row"),
    ],
)
def test_bad_peer_rows_are_refused(tmp_path, rows, match):
    doc = yaml.safe_load((REPO / "configs" / "study.yaml").read_text())
    doc["rows"] = rows
    p = tmp_path / "study.yaml"
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(StudyError, match=match):
        load_study_config(p)
    doc["rows"] = {"R0": {"peer": "lerobot_act"}}
    doc["peer"] = {"epochs": 3}
    p.write_text(yaml.safe_dump(doc))
    with pytest.raises(StudyError, match="peer: unknown options"):
        load_study_config(p)


def test_a_run_with_the_peer_row_and_no_lerobot_venv_stops_before_anything_runs(tmp_path):
    from atomvla_core.study.pipeline import run_study

    doc = yaml.safe_load((REPO / "configs" / "study.yaml").read_text())
    doc["peer"]["python"] = str(tmp_path / "no-venv" / "bin" / "python")
    p = tmp_path / "study.yaml"
    p.write_text(yaml.safe_dump(doc))
    cfg = load_study_config(p)
    out = tmp_path / "out"
    with pytest.raises(StudyError, match=r"rows \['R0'\].*make lerobot-venv.*--rows"):
        run_study(cfg, out, rows=["R0", "R3"], echo=lambda _m: None)
    assert not out.exists()  # nothing ran
    said: list[str] = []
    run_study(cfg, out, rows=["R0"], dry_run=True, echo=said.append)  # a dry run still lists the plan
    assert any("train/R0: would run" in m for m in said)
