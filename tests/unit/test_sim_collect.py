"""Scripted-demo collection, the parts that need no physics: schedules, poses, options, messages."""

from __future__ import annotations

import io

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.data import cdr
from atomvla_core.data.mcap_reader import BagReader
from atomvla_core.data.mcap_writer import EpisodeMetadata
from atomvla_core.data.recording_topics import (
    CAMERA_TOPICS,
    INSTRUCTION,
    command_arm,
    command_gripper,
    feedback_arm,
    feedback_gripper,
    recording_topics,
)
from atomvla_core.robot import JOINT_NAMES
from atomvla_core.sim.tasks import pose_matrix
from atomvla_core.sim.collect import (
    CollectConfig,
    CollectSummary,
    EpisodeResult,
    _steps_at,
    collect_demos,
    episode_name,
    grasp_aim,
    ground_truth_subtasks,
)
from atomvla_core.sim.demo_recording import CAMERA_FRAME_IDS, JPEG_FORMAT, VendorTopicRecorder


def test_camera_schedule_stays_within_one_physics_step_of_the_ideal_grid() -> None:
    step_of = _steps_at(15.0, 0.002)  # 33.33 physics steps per frame
    steps = np.array([step_of(k) for k in range(600)])
    ideal = np.arange(600) / 15.0
    err = steps * 0.002 - ideal
    assert steps[0] == 0 and np.all(np.diff(steps) > 0)
    assert err.min() >= -1e-9 and err.max() < 0.002  # never early, less than a step late
    assert set(np.diff(steps)) == {33, 34}


def test_feedback_schedule_is_regular_when_the_rate_divides_the_physics_rate() -> None:
    step_of = _steps_at(100.0, 0.002)
    assert [step_of(j) for j in range(6)] == [0, 5, 10, 15, 20, 25]


def test_pose_matrix_matches_mujoco_quaternion_convention() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q)
        pos = rng.uniform(-1, 1, 3)
        T = pose_matrix(np.concatenate([pos, 3.0 * q]))  # not normalised on purpose
        np.testing.assert_allclose(T[:3, :3], ref.reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], pos)
        np.testing.assert_allclose(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("text,expected", [("320x180", (320, 180)), ("64X36", (64, 36))])
def test_parse_image_size(text: str, expected: tuple[int, int]) -> None:
    from atomvla_core.cli.parsing import parse_size

    assert parse_size(text) == expected


@pytest.mark.parametrize("text", ["320", "320x180x3", "wide", "320x"])
def test_parse_image_size_rejects_malformed_sizes(text: str) -> None:
    from atomvla_core.cli.parsing import parse_size

    with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
        parse_size(text)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"feedback_rate_hz": 1000.0}, "feedback_rate_hz"),
        ({"feedback_rate_hz": 10.0}, "feedback_rate_hz"),
        ({"image_size": (8, 8)}, "image_size"),
        ({"cameras": ("wrist_left",)}, "head camera"),
        ({"jpeg_quality": 0}, "jpeg_quality"),
        ({"settle_s": -1.0}, "settle_s"),
        ({"grasp_jitter_m": 0.05}, "grasp_jitter_m"),
        ({"grasp_jitter_deg": 60.0}, "grasp_jitter_deg"),
    ],
)
def test_collect_config_rejects_bad_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CollectConfig(**kwargs)


def test_unknown_task_and_bad_counts_are_refused_before_anything_runs(tmp_path) -> None:
    with pytest.raises(ValueError, match="unknown sim task 'cube_to_cup'"):
        collect_demos("cube_to_cup", 1, tmp_path, progress=False)
    with pytest.raises(ValueError, match="episodes=0"):
        collect_demos("cube_to_bowl", 0, tmp_path, progress=False)


def test_an_interrupted_collection_resumes_to_the_uninterrupted_result(tmp_path) -> None:
    """Run again, `sim collect` keeps the episodes its log says are done and collects the rest; a
    file a killed run left half-written is collected again."""
    from atomvla_core.data.mcap_reader import BagReader

    cfg = CollectConfig(image_size=(32, 18), settle_s=0.2, cameras=("head",))
    t0 = 1_700_000_000_000_000_000
    straight = collect_demos("cube_to_bowl", 2, tmp_path / "a", seed=0, config=cfg, progress=False, start_time_ns=t0)
    assert straight.kept and len(straight.results) == 2
    part = collect_demos("cube_to_bowl", 1, tmp_path / "b", seed=0, config=cfg, progress=False, start_time_ns=t0)
    first = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "b").glob("*.mcap")}
    half = tmp_path / "b" / f"{episode_name('cube_to_bowl', 1)}.mcap"
    half.write_bytes((tmp_path / "a" / half.name).read_bytes()[:5000])  # killed while writing episode 1
    resumed = collect_demos("cube_to_bowl", 2, tmp_path / "b", seed=0, config=cfg, progress=False, start_time_ns=t0)
    assert [(r.seed, r.outcome, r.frames) for r in resumed.results] == [
        (r.seed, r.outcome, r.frames) for r in straight.results
    ]
    again = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "b").glob("*.mcap")}
    assert all(again[n] == t for n, t in first.items()), "finished episodes were collected again"
    assert len(part.results) == 1 and again[half.name] != first.get(half.name)
    for r in straight.kept:
        ours = [(m.topic, m.log_time_ns, bytes(m.data)) for m in BagReader(r.path).iter_messages()]
        theirs = [
            (m.topic, m.log_time_ns, bytes(m.data)) for m in BagReader(tmp_path / "b" / r.path.name).iter_messages()
        ]
        assert ours == theirs, r.name
    # the same seeds under other settings are not collected over these silently
    with pytest.raises(ValueError, match="other settings .*--overwrite"):
        collect_demos(
            "cube_to_bowl",
            1,
            tmp_path / "b",
            seed=0,
            config=CollectConfig(image_size=(32, 18), perturbation="height", cameras=("head",)),
        )
    with pytest.raises(ValueError, match="other settings .*--overwrite"):  # cameras are a setting too
        collect_demos(
            "cube_to_bowl", 1, tmp_path / "b", seed=0, config=CollectConfig(image_size=(32, 18), settle_s=0.2)
        )
    # a complete episode file that no log line lists (an older collection, someone's own) is not replaced
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / half.name).write_bytes((tmp_path / "a" / half.name).read_bytes())
    with pytest.raises(ValueError, match="does not list .*--overwrite"):
        collect_demos("cube_to_bowl", 2, tmp_path / "c", seed=0, config=cfg, progress=False)
    assert (tmp_path / "c" / half.name).read_bytes() == (tmp_path / "a" / half.name).read_bytes()


def test_vendor_messages_round_trip_through_the_episode_file(tmp_path) -> None:
    path = tmp_path / "ep.mcap"
    rec = VendorTopicRecorder(
        path, EpisodeMetadata(instruction="put the red cube into the bowl"), ("head", "wrist_left", "wrist_right")
    )
    q = np.arange(14, dtype=float) / 10.0
    v, f = q + 100.0, q + 200.0
    img = np.zeros((18, 32, 3), dtype=np.uint8)
    img[:, :, 0] = 200
    t = 1_700_000_000_000_000_000
    rec.instruction("put the red cube into the bowl", t)
    rec.feedback(t, q, v, f)
    rec.camera_frames(t, {c: img for c in CAMERA_TOPICS})
    rec.commands(t, q)
    rec.close("success", "scripted expert seed 0")

    r = BagReader(path)
    assert {tp.topic for tp in recording_topics()} == set(r.topics())
    assert all(ch.qos for ch in r.topics().values()), "every channel carries offered_qos_profiles"
    assert r.metadata("rosbag2") is not None
    assert r.metadata("atomvla")["outcome"] == "success"
    msgs = {m.topic: m.data for m in r.iter_messages()}
    left = cdr.decode_joint_state(msgs[feedback_arm("left")])
    assert left.stamp_ns == t and left.name == [f"left_arm_joint{i}" for i in range(1, 7)]
    np.testing.assert_array_equal(left.position, q[0:6])
    np.testing.assert_array_equal(left.velocity, v[0:6])
    np.testing.assert_array_equal(left.effort, f[0:6])
    grip = cdr.decode_joint_state(msgs[feedback_gripper("right")])
    assert grip.name == ["right_gripper"] and grip.position.tolist() == [q[13]] and grip.velocity.tolist() == [v[13]]
    cmd = cdr.decode_joint_state(msgs[command_arm("right")])
    assert cmd.name == [] and cmd.stamp_ns == t and cmd.position.tolist() == q[7:13].tolist() and len(cmd.velocity) == 0
    assert cdr.decode_joint_state(msgs[command_gripper("left")]).position.tolist() == [q[6]]
    cam = cdr.decode_compressed_image(msgs[CAMERA_TOPICS["wrist_left"]])
    assert cam.format == JPEG_FORMAT and cam.frame_id == CAMERA_FRAME_IDS["wrist_left"] and cam.stamp_ns == t
    import simplejpeg

    decoded = simplejpeg.decode_jpeg(bytes(cam.data), colorspace="RGB")
    assert decoded.shape == img.shape and abs(int(decoded[..., 0].mean()) - 200) < 5
    assert cdr.decode_string(msgs[INSTRUCTION]) == "put the red cube into the bowl"
    assert len(JOINT_NAMES) == 14


def test_summary_counts_and_table(tmp_path) -> None:
    s = CollectSummary("cube_to_bowl", tmp_path)
    s.results = [
        EpisodeResult(
            "cube_to_bowl_seed0000",
            0,
            "left",
            "success",
            frames=200,
            duration_s=200 / 15,
            wall_s=4.0,
            bytes=3_000_000,
            kept=True,
        ),
        EpisodeResult(
            "cube_to_bowl_seed0001",
            1,
            "right",
            "failure",
            "the red cube was not lifted",
            frames=190,
            duration_s=190 / 15,
            wall_s=6.0,
            bytes=0,
            kept=False,
        ),
    ]
    tot = s.totals()
    assert (tot["episodes"], tot["successes"], tot["kept"], tot["frames"]) == (2, 1, 1, 200)
    assert tot["megabytes"] == pytest.approx(3.0) and tot["wall_s_per_episode"] == pytest.approx(5.0)
    from rich.console import Console

    buf = io.StringIO()
    s.render(Console(file=buf, width=120))
    text = buf.getvalue()
    assert "failure (not kept)" in text and "not lifted" in text
    assert "2 episodes, 1 successes (50%), 1 kept: 200 frames" in text


def test_ground_truth_names_follow_a_paraphrased_instruction_and_cover_the_episode() -> None:
    from atomvla_core.subtasks.schema import Subtask

    plan = (Subtask("Pick up the red cube", 0, 90), Subtask("Place the red cube into the bowl", 91, 180))
    subs, problems = ground_truth_subtasks(plan, 196, "grab the crimson cube and set it in the bowl")
    assert problems == []
    assert subs == (
        Subtask("Pick up the crimson cube", 0, 90),
        Subtask("Place the crimson cube into the bowl", 91, 195),
    )
    subs, problems = ground_truth_subtasks(plan, 196, "put the red cube into the bowl")
    assert problems == [] and [s.instruction for s in subs] == [s.instruction for s in plan]
    # An instruction that is no pick-and-place: the layout names are kept and the problem is reported.
    subs, problems = ground_truth_subtasks(plan, 196, "tidy up the table")
    assert subs[0].instruction == "Pick up the red cube" and problems and "red cube" in problems[0]


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    jitter_m=st.floats(0.0, 0.03),
    jitter_deg=st.floats(0.0, 45.0),
    yaw=st.floats(-np.pi, np.pi),
)
def test_grasp_aim_stays_within_its_bounds_and_depends_only_on_the_seed(seed, jitter_m, jitter_deg, yaw) -> None:
    c, s_ = np.cos(yaw), np.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, -s_, 0], [s_, c, 0], [0, 0, 1]]
    pose[:3, 3] = (0.5, 0.1, 0.74)
    aim, (dx, dy, dyaw) = grasp_aim(pose, seed, jitter_m, jitter_deg)
    again, applied = grasp_aim(pose, seed, jitter_m, jitter_deg)
    np.testing.assert_array_equal(aim, again)
    assert np.hypot(dx, dy) <= jitter_m + 1e-12 and abs(dyaw) <= np.radians(jitter_deg) + 1e-12
    np.testing.assert_allclose(aim[:3, 3], pose[:3, 3] + (dx, dy, 0.0), atol=1e-12)  # height unchanged
    np.testing.assert_allclose(aim[:3, :3] @ aim[:3, :3].T, np.eye(3), atol=1e-12)  # still a rotation
    turned = np.arctan2(aim[1, 0], aim[0, 0]) - yaw
    assert abs((turned - dyaw + np.pi) % (2 * np.pi) - np.pi) < 1e-9  # about the vertical, by dyaw
    if jitter_m == 0 and jitter_deg == 0:
        np.testing.assert_array_equal(aim, pose)
