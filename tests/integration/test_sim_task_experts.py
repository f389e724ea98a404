"""The new tasks' scripted experts in MuJoCo (issue 27) and their demos through `sim collect`.

`atomvla sim expert-check` measured each expert on 100 development seeds per setting (>= 95 %,
results/experts/); here a few held-out seeds per task guard against a regression: an expert
that broke fails most of them."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from atomvla_core.cli import app
from atomvla_core.data.extract import ExtractionConfig, extract_episode
from atomvla_core.subtasks.annotate import load_sidecar_subtasks
from atomvla_core.subtasks.validate import check_invariants

pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    "task,perturbation",
    [
        ("stack_bowls", "height"),
        ("fruit_into_basket", "position"),
        ("open_drawer", "distractor"),
        ("drawer_tidy", "none"),
        ("hang_cup", "height"),
    ],
)
def test_the_expert_succeeds_on_held_out_seeds(task, perturbation):
    from atomvla_core.sim.expert_check import check_expert

    c = check_expert(task, range(1200, 1204), perturbation, progress=False)
    print(f"{task} {perturbation}: {c.successes}/{c.n} {c.failures}")
    assert c.successes >= 3, c.failures  # 100-seed figures: 95-100 %; 4 tries at 95 % miss twice 1.4 % of the time


def test_a_drawer_tidy_demo_records_four_subtasks_that_match_the_gripper(tmp_path):
    out = tmp_path / "demos"
    res = CliRunner().invoke(
        app,
        [
            "sim",
            "collect",
            "--task",
            "drawer_tidy",
            "--episodes",
            "1",
            "--seed",
            "1300",
            "--out",
            str(out),
            "--image-size",
            "64x36",
            "--cameras",
            "head",
            "--keep-failures",
        ],
    )
    assert res.exit_code == 0, res.output
    (path,) = sorted(out.glob("*.mcap"))
    ep = extract_episode(path, ExtractionConfig(cameras=("head",)))
    subs = load_sidecar_subtasks(path, len(ep), ep.instruction)
    assert [s.instruction for s in subs] == [
        "Open the drawer",
        "Pick up the red cube",
        "Place the red cube into the drawer",
        "Close the drawer",
    ]
    assert check_invariants(subs, len(ep), ep.instruction) == []
    assert "1 episodes, 1 successes" in " ".join(res.output.split())
    # the gripper closes once in each of the three grasping stages (handle, cube, handle again)
    from atomvla_core.data.mcap_reader import BagReader
    from atomvla_core.robot import gripper_index

    g = ep.action[:, gripper_index(BagReader(path).metadata("atomvla")["sim_arm"])]
    for s in (subs[0], subs[1], subs[3]):
        assert g[s.start_frame : s.end_frame + 1].min() == 0.0, s
