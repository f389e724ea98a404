"""`atomvla eval ros`: two short episodes over the real node graph, started once and reset between.

Uses the demo checkpoint (checkpoints/demo); what is checked is the plumbing (reset, chunks,
motion, report), not the policy's skill. The command isolates itself (own namespace as root).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from atomvla_core.robot import home_position
from atomvla_core.sim.tasks import make_layout

REPO = Path(__file__).resolve().parents[2]
CKPT = REPO / "checkpoints" / "demo"

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_eval_ros_resets_the_shim_between_episodes_and_writes_the_eval_sim_report(tmp_path):
    assert (CKPT / "config.json").is_file(), f"{CKPT} missing: run scripts/train_demo_checkpoint.sh"
    out = tmp_path / "report"
    seed = 1000
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    r = subprocess.run(
        [
            sys.executable,
            "-P",
            "-m",
            "atomvla_core.cli",
            "eval",
            "ros",
            "--episodes",
            "2",
            "--seed",
            str(seed),
            "--max-duration",
            "6",
            "--camera-size",
            "160x90",
            "--out",
            str(out),
            "--checkpoint",
            str(CKPT),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "none: " in r.stdout and "95 % Wilson" in r.stdout

    doc = json.loads((out / "metrics.json").read_text())
    assert doc["format"] == "atomvla-eval-sim/1" and doc["runner"] == "ros"
    assert {"checkpoint", "config", "per_perturbation", "overall", "episodes"} <= doc.keys()
    row = doc["per_perturbation"][0]
    assert row["perturbation"] == "none" and row["episodes"] == 2 and len(row["ci95"]) == 2
    assert (out / "index.html").is_file() and "ROS graph" in (out / "index.html").read_text()

    eps = doc["episodes"]
    assert [e["seed"] for e in eps] == [seed, seed + 1]
    assert eps[1]["episode_index"] == eps[0]["episode_index"] + 1  # one shim, reset in between
    home = home_position()
    for e in eps:
        # the shim's initial layout is the one of this episode's seed (not the previous one's)
        expected = json.loads(json.dumps(make_layout("cube_to_bowl", e["seed"], "none").to_dict()))
        assert e["layout"] == expected
        # tracking_fault: on a loaded 2-core machine the shim drops physics steps and lags its
        # command (issue 14 section 2); the streamer's latch ending the episode is then correct.
        # This test checks resets and the report, not tracking.
        assert e["end_reason"] in ("success", "timeout", "tracking_fault"), e["notes"]
        assert e["duration_s"] >= (6.0 if e["end_reason"] == "timeout" else 0.0) - 0.1
        # each episode starts at the home pose, not where the previous one ended
        assert np.allclose(np.asarray(e["start_position"])[np.r_[0:6, 7:13]], home[np.r_[0:6, 7:13]], atol=0.05)
        # inferences are the chunks the observer saw on /atomvla/action_chunk, a subscription of its
        # own: under load DDS can hand it the episode's last chunks after the streamer accepted them
        assert e["chunks_accepted"] > 0 and e["inferences"] >= e["chunks_accepted"] - 2, e["notes"]
        assert e["max_arm_motion_rad"] > 0.02, "the robot did not move"
        assert e["streamer"]["state"] in ("following", "holding", "stopped_by_watchdog")
    assert eps[0]["layout"] != eps[1]["layout"]
