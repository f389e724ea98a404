"""LIBERO's protocol constants, the observation the policy is given (against a hand-made env
observation) and the summary's intervals and PRO table; the env itself: test_libero_env.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.libero.protocol import (
    AGENTVIEW,
    DUMMY_ACTION,
    ENV_SEED,
    MAX_STEPS,
    WAIT_STEPS,
    WRIST,
    ProtocolError,
    base_suite,
    camera_image,
    check_actions,
    max_steps,
    policy_input,
    prompt_source,
    quat_to_axis_angle,
    resize_with_pad,
    robot_state,
)
from atomvla_core.libero.summary import markdown_table, pro_table, summarise, text_report


def test_the_published_clients_constants():
    assert MAX_STEPS == {
        "libero_spatial": 220,
        "libero_object": 280,
        "libero_goal": 300,
        "libero_10": 520,
        "libero_90": 400,
    }
    assert (ENV_SEED, WAIT_STEPS, DUMMY_ACTION) == (7, 10, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0))
    assert max_steps("libero_10_lan") == 520 and max_steps("libero_object_swap") == 280
    assert base_suite("libero_goal_task") == "libero_goal"
    with pytest.raises(ProtocolError, match="unknown LIBERO suite 'libero_91'.*libero_spatial_lan"):
        base_suite("libero_91")
    with pytest.raises(ProtocolError):
        base_suite("libero_90_lan")  # LIBERO-PRO perturbs the four base suites only


def test_the_prompt_comes_from_the_bddl_only_where_pro_rewords_it():
    assert prompt_source("libero_spatial") == "task"
    assert prompt_source("libero_spatial_object") == "task" and prompt_source("libero_spatial_swap") == "task"
    assert prompt_source("libero_spatial_lan") == "env" and prompt_source("libero_10_task") == "env"
    assert prompt_source("libero_spatial_lan", "task") == "task"
    with pytest.raises(ProtocolError, match="--prompt"):
        prompt_source("libero_spatial", "bddl")


def _quat_xyzw(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([axis * math.sin(angle / 2), [math.cos(angle / 2)]])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    st.floats(1e-4, 2 * math.pi - 1e-4),
)
def test_axis_angle_of_a_quaternion_is_its_axis_times_its_angle(axis, angle):
    axis = np.asarray(axis)
    aa = quat_to_axis_angle(_quat_xyzw(axis, angle))
    np.testing.assert_allclose(aa, axis / np.linalg.norm(axis) * angle, atol=1e-6)


def test_axis_angle_of_the_identity_is_zero_and_w_is_clamped():
    assert np.array_equal(quat_to_axis_angle(np.array([0.0, 0.0, 0.0, 1.0])), np.zeros(3))
    assert np.all(np.isfinite(quat_to_axis_angle(np.array([0.0, 0.0, 1e-9, 1.0 + 1e-12]))))


def _obs(h=256, w=256) -> dict:
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([yy % 256, xx % 256, (yy + xx) % 256], -1).astype(np.uint8)
    return {
        AGENTVIEW: img,
        WRIST: img[:, ::-1].copy(),
        "robot0_eef_pos": np.array([0.1, -0.2, 1.0]),
        "robot0_eef_quat": _quat_xyzw(np.array([0.0, 0.0, 1.0]), math.pi / 2),
        "robot0_gripper_qpos": np.array([0.039, -0.039]),
    }


def test_the_request_is_what_openpis_libero_client_sends():
    obs = _obs()
    req = policy_input(obs, "put the bowl on the plate", 256)
    assert set(req) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    # rotated 180 degrees: the renderer's bottom-right pixel is the policy's top-left
    assert np.array_equal(req["observation/image"], obs[AGENTVIEW][::-1, ::-1])
    assert np.array_equal(req["observation/wrist_image"][0, 0], obs[WRIST][-1, -1])
    np.testing.assert_allclose(
        req["observation/state"], [0.1, -0.2, 1.0, 0.0, 0.0, math.pi / 2, 0.039, -0.039], atol=1e-12
    )
    small = policy_input(obs, "p", 224)["observation/image"]
    assert small.shape == (224, 224, 3) and small.dtype == np.uint8
    with pytest.raises(ProtocolError, match="robot0_eef_quat"):
        robot_state({k: v for k, v in obs.items() if k != "robot0_eef_quat"})
    with pytest.raises(ProtocolError, match="rendered"):
        camera_image({**obs, WRIST: None}, WRIST, 224)


def test_resize_with_pad_keeps_the_aspect_ratio_on_black():
    img = np.full((100, 200, 3), 255, dtype=np.uint8)
    out = resize_with_pad(img, 100, 100)
    assert out.shape == (100, 100, 3)
    assert out[:24].max() == 0 and out[-24:].max() == 0 and out[26:74].min() == 255  # 50 rows of image, centred
    assert resize_with_pad(img, 100, 200) is img  # already the size: untouched


def test_actions_must_be_seven_wide_and_finite():
    assert check_actions(np.zeros((10, 7))).shape == (10, 7)
    assert check_actions(np.zeros(7)).shape == (1, 7)
    with pytest.raises(ProtocolError, match=r"shape \(10, 14\).*LIBERO's embodiment"):
        check_actions(np.zeros((10, 14)))
    with pytest.raises(ProtocolError, match="non-finite"):
        check_actions(np.full((4, 7), np.nan))


def _ep(suite, task, i, success, steps=100):
    return dict(
        suite=suite,
        task_id=task,
        task=f"t{task}",
        instruction=f"do {task}",
        init_state=i,
        success=success,
        steps=steps,
        inferences=steps // 4,
        wall_s=30.0,
        policy_s=1.0,
        render_steps=steps // 4 + 1,
        env_s=20.0,
        video="",
    )


def test_summary_counts_per_task_and_suite_with_wilson_intervals_and_the_pro_table():
    eps = [_ep("libero_spatial", 0, i, i < 9) for i in range(10)] + [
        _ep("libero_spatial", 1, i, i < 1) for i in range(10)
    ]
    eps += [_ep("libero_spatial_lan", 0, i, i < 3) for i in range(10)]
    s = summarise(eps)
    assert s["libero_spatial"]["overall"]["successes"] == 10 and s["libero_spatial"]["overall"]["trials"] == 20
    lo, hi = s["libero_spatial"]["tasks"][0]["wilson95"]
    assert lo < 0.9 < hi and 0.5 < lo  # 9/10
    assert s["libero_spatial"]["episodes_per_hour"] == pytest.approx(120.0)
    (row,) = pro_table(s)
    assert row["suite"] == "libero_spatial" and row["Sem"]["successes"] == 3 and row["Obj"] is None
    assert "LIBERO-PRO" in text_report(s) and "3/10 = 30.0 %" in text_report(s)


def test_the_results_table_has_a_row_per_result_and_base_suite_and_says_what_was_not_run():
    eps = [_ep("libero_spatial", 0, i, i < 9) for i in range(10)]
    eps += [_ep("libero_spatial_lan", 0, i, i < 3) for i in range(10)]
    s = summarise(eps)
    doc = {"run": {"policy": "checkpoints/x"}, "suites": s, "pro_table": pro_table(s)}
    lines = markdown_table([("a.json", doc), ("b.json", {"run": {"policy": "expert"}, "suites": s})]).splitlines()
    assert lines[0].split("|")[4:9] == [" original ", " Obj ", " Pos ", " Sem ", " Task "]
    assert len(lines) == 4  # header, rule, one row per result (one base suite each)
    cells = [c.strip() for c in lines[2].split("|")[1:-1]]
    assert cells[:3] == ["`a.json`", "`checkpoints/x`", "libero_spatial"]
    assert cells[3].startswith("9/10 = 90 %") and cells[6].startswith("3/10 = 30 %")
    assert cells[4] == cells[5] == cells[7] == "not run"
    assert lines[3].split("|")[3:7] == lines[2].split("|")[3:7]  # the table rebuilt from "suites" alone


def test_eval_libero_needs_exactly_one_policy_and_a_known_suite(tmp_path):
    from typer.testing import CliRunner

    from atomvla_core.cli import app

    runner = CliRunner()

    class Run:
        def __init__(self, *args):
            r = runner.invoke(app, ["eval", *args, "--out", str(tmp_path / "o")])
            self.exit_code = r.exit_code
            self.output = r.output + (str(r.exception) if r.exception else "")  # UserError: main() prints it

    run = Run

    r = run("libero", "--suite", "libero_spatial")
    assert r.exit_code != 0 and "give one of --checkpoint" in r.output
    r = run("libero", "--suite", "libero_spatial", "--policy", "expert", "--server", "ws://127.0.0.1:9")
    assert r.exit_code != 0 and "give one of --checkpoint" in r.output
    r = run("libero", "--suite", "libero_spatial", "--policy", "oracle")
    assert r.exit_code != 0 and "the harness knows 'expert'" in r.output
    r = run("libero-pro", "--suite", "libero_90", "--policy", "expert")
    assert r.exit_code != 0 and "LIBERO-PRO perturbs libero_goal" in r.output
    r = run("libero", "--suite", "libero_spatial", "--policy", "expert", "--prompt", "file")
    assert r.exit_code != 0 and "--prompt" in r.output
    assert not (tmp_path / "o").exists()  # nothing ran
