"""`atomvla study reward-check` with a world model (a tiny one trained here on synthetic data): the
world model's terms appear per candidate and combine as method.md's reward."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app

pytestmark = pytest.mark.slow


def test_the_world_models_terms_combine_into_its_reward(tmp_path):
    wm = tmp_path / "wm"
    res = CliRunner().invoke(
        app, ["train", "world-model", "--config", "tiny", "--synthetic", "--steps", "2", "--out", str(wm)]
    )
    assert res.exit_code == 0, res.output
    out = tmp_path / "rc.json"
    res = CliRunner().invoke(
        app,
        [
            "study",
            "reward-check",
            "--task",
            "open_drawer",
            "--episodes",
            "1",
            "--k",
            "3",
            "--world-model",
            str(wm),
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "progress  reward" in res.output and "Spearman" in res.output
    rep = json.loads(out.read_text())
    assert set(rep["summary"]["progress"]) == {"random", "deviation", "e_sub", "e_goal", "reward", "reward_z"}
    for s in rep["states"]:
        sc = {k: np.array(v) for k, v in s["scores"].items()}
        # r = -(0.3 E_sub + 0.4 E_goal + 0.3 D); the scores are the negated terms
        np.testing.assert_allclose(
            sc["reward"], 0.3 * sc["e_sub"] + 0.4 * sc["e_goal"] + 0.3 * sc["deviation"], atol=1e-5
        )
        assert s["success"][0] == 1  # the expert's own chunk
        # reward_z: each term standardised over the state's candidates, then the same weights
        z = {k: (sc[k] - sc[k].mean()) / sc[k].std() for k in ("e_sub", "e_goal", "deviation")}
        np.testing.assert_allclose(
            sc["reward_z"], 0.3 * z["e_sub"] + 0.4 * z["e_goal"] + 0.3 * z["deviation"], atol=1e-6
        )


def test_a_missing_world_model_is_a_clear_error(tmp_path):
    res = CliRunner().invoke(
        app,
        [
            "study",
            "reward-check",
            "--episodes",
            "1",
            "--world-model",
            str(tmp_path / "nope"),
            "--out",
            str(tmp_path / "r.json"),
        ],
    )
    assert res.exit_code != 0
    assert "not a world-model checkpoint" in res.output + str(res.exception)
