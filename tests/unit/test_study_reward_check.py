"""The reward-vs-sim check (study/reward_check.py): rank correlation, exact replays from a saved
MuJoCo state, and the check itself on real episodes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.sim import RenderConfig, SimConfig, SimRobot
from atomvla_core.study.reward_check import RewardCheckConfig, average_ranks, reward_check, spearman


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=2, max_size=12))
def test_spearman_matches_scipy_with_ties(pairs):
    from scipy.stats import spearmanr

    a, b = np.array(pairs, dtype=float).T
    rho = spearman(a, b)
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        assert rho is None
    else:
        assert rho == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)
    r = average_ranks(a)
    assert r.sum() == pytest.approx(len(a) * (len(a) + 1) / 2)  # ties share ranks, the total stays


def test_a_saved_state_replays_bit_for_bit_and_belongs_to_its_layout():
    sim = SimRobot(SimConfig(render=RenderConfig(cameras={})))
    sim.reset("drawer_tidy", 1000, render=False)
    q = sim.joint_position()
    q[0] += 0.3
    sim.set_targets(q)
    sim.advance(40)
    saved = sim.save_state()
    runs = []
    for _ in range(2):
        sim.restore_state(saved)
        sim.set_targets(q + 0.1)
        sim.advance(120)
        runs.append((sim.data.qpos.copy(), sim.time, sim.physics_steps, sim.targets))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1:3] == runs[1][1:3]
    np.testing.assert_array_equal(runs[0][3], runs[1][3])
    assert not np.array_equal(runs[0][0], saved["physics"][: len(runs[0][0])])  # it did move
    # a later reset to the same layout compiles the same scene: the state continues there exactly
    sim.reset("drawer_tidy", 1000, render=False)
    sim.restore_state(saved)
    sim.set_targets(q + 0.1)
    sim.advance(120)
    np.testing.assert_array_equal(sim.data.qpos, runs[0][0])
    sim.reset("drawer_tidy", 1001, render=False)
    with pytest.raises(ValueError, match="another layout"):
        sim.restore_state(saved)


def test_the_check_replays_the_expert_and_ranks_by_deviation():
    rep = reward_check("cube_to_bowl", [1000, 1001], config=RewardCheckConfig(k=5), progress=False)
    states = rep["states"]
    assert len(states) == 6 and not rep["skipped"]  # 3 states along each of 2 plans
    for s in states:
        assert len(s["progress"]) == len(s["success"]) == 5 and s["sigmas"][0] == 0.0
        # candidate 0 is the expert's own chunk: from the saved state the demonstration goes on as it was
        assert s["success"][0] == 1
        assert s["scores"]["deviation"][0] == max(s["scores"]["deviation"]) == 0.0
    prog = rep["summary"]["progress"]
    assert prog["deviation"]["states"] == 6
    # perturbing the expert's chunk costs progress: the deviation ranks candidates like the sim does
    assert prog["deviation"]["mean"] > 0.3, prog
    assert set(rep["summary"]["progress"]) == {"random", "deviation"}  # no world model given


def test_config_checks():
    with pytest.raises(ValueError, match="k=1"):
        RewardCheckConfig(k=1)
    with pytest.raises(ValueError, match="fractions"):
        RewardCheckConfig(fractions=(1.2,))
    with pytest.raises(ValueError, match="sigmas"):
        RewardCheckConfig(sigmas=(0.0,))


def test_the_table_gives_each_scorers_mean_and_interval_and_a_dash_where_a_report_has_none():
    from atomvla_core.study.reward_check import markdown_table

    with_wm = {"summary": {"progress": {k: {"mean": 0.5, "ci95": [0.25, 0.75], "states": 3} for k in
                                        ("random", "deviation", "e_sub", "e_goal", "reward", "reward_z")}}}  # fmt: skip
    no_wm = {"summary": {"progress": {"random": {"mean": -0.1, "ci95": [-0.2, 0.0], "states": 3},
                                      "deviation": {"mean": None, "ci95": None, "states": 0}}}}  # fmt: skip
    rows = markdown_table([("cube_to_bowl", with_wm), ("open_drawer", no_wm)]).splitlines()
    assert rows[0].startswith("| task | random | -D |") and len(rows) == 4
    assert rows[2] == "| cube_to_bowl | " + " | ".join(["+0.50 [+0.25, +0.75]"] * 6) + " |"
    assert rows[3] == "| open_drawer | -0.10 [-0.20, +0.00] | - | - | - | - | - |"
