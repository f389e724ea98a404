"""MCAP -> Episode: resampling, head-stamp sync, 14-D state/action, and every kind of bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from atomvla_core.data.extract import ExtractionConfig, ExtractionError, extract_episode, plan_episode
from atomvla_core.data.recording_topics import CAMERA_TOPICS, command_arm, feedback_gripper
from atomvla_core.data.synthetic import (
    NS,
    T0_NS,
    Defects,
    decode_frame_index,
    joint_trajectory,
    write_synthetic_episode,
)

SMALL = dict(duration_s=3.0, camera_hz=30.0, joint_hz=200.0, image_size=(64, 48))


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    d = tmp_path_factory.mktemp("extract")
    se = write_synthetic_episode(d / "clean.mcap", **SMALL)
    return se, extract_episode(se.path)


def _head_stamps(path: Path) -> np.ndarray:
    from atomvla_core.data import cdr
    from atomvla_core.data.mcap_reader import BagReader

    r = BagReader(path)
    return np.array([cdr.header_stamp_ns(m.data) for m in r.iter_messages(topics=[CAMERA_TOPICS["head"]])])


def test_clean_episode_is_resampled_and_synced(clean):
    se, ep = clean
    assert ep.fps == 15.0 and 43 <= len(ep) <= 45
    np.testing.assert_allclose(ep.timestamps, np.arange(len(ep)) / 15.0)
    assert ep.instruction == se.instruction and ep.success is True
    assert ep.meta["extraction_report"]["counters"] == {}
    # every frame's sample time is a real head stamp; the picked frames step by 2 (30 Hz -> 15 Hz)
    stamps = _head_stamps(se.path)
    assert set(ep.meta["sample_times_ns"]) <= set(stamps)
    head_idx = [decode_frame_index(ep.images["head"][k]) for k in range(len(ep))]
    assert np.all(np.diff(head_idx) == 2)
    # wrist frames: nearest in stamp to the head frame (30 Hz streams with a phase offset -> skew < 1/60 s)
    for cam in ("wrist_left", "wrist_right"):
        w_idx = np.array([decode_frame_index(ep.images[cam][k]) for k in range(len(ep))])
        assert np.all(np.abs(np.diff(w_idx) - 2) <= 1)


def test_state_and_action_in_14d_order(clean):
    se, ep = clean
    t = (ep.meta["sample_times_ns"] - T0_NS) / NS
    assert ep.state.shape == ep.action.shape == (len(ep), 14) and ep.state.dtype == np.float32
    # state: feedback interpolated at the head stamp
    np.testing.assert_allclose(ep.state, joint_trajectory(t), atol=2e-3)
    # action: last command at or before the stamp; commands lead the feedback by 0.1 s at 30 Hz
    t_cmd = np.floor(t * 30.0) / 30.0
    np.testing.assert_allclose(ep.action, joint_trajectory(t_cmd + 0.1), atol=1e-4)
    assert np.all((ep.state[:, 6] >= 0) & (ep.state[:, 6] <= 100))  # gripper units stay 0..100


def test_other_rate_and_resize(clean):
    se, _ = clean
    ep = extract_episode(se.path, ExtractionConfig(fps=10.0, image_size=(32, 24), cameras=("head",)))
    assert set(ep.images) == {"head"} and ep.images["head"].shape[1:] == (24, 32, 3)
    assert 28 <= len(ep) <= 30


def test_missing_topic_is_a_clear_error(tmp_path):
    p = write_synthetic_episode(tmp_path / "m.mcap", defects=Defects(omit_topics=(command_arm("left"),)), **SMALL).path
    with pytest.raises(ExtractionError, match="required topic.*target_joint_state_arm_left"):
        plan_episode(p)
    q = write_synthetic_episode(
        tmp_path / "w.mcap", defects=Defects(omit_topics=(CAMERA_TOPICS["wrist_left"],)), **SMALL
    ).path
    with pytest.raises(ExtractionError, match="--cameras"):
        plan_episode(q)
    assert len(plan_episode(q, ExtractionConfig(cameras=("head", "wrist_right")))) > 40


def test_out_of_order_and_zero_stamps_are_repaired_and_counted(tmp_path, clean):
    _, ref = clean
    p = write_synthetic_episode(
        tmp_path / "o.mcap", defects=Defects(shuffle_feedback=True, zero_stamps=3), **SMALL
    ).path
    ep = extract_episode(p)
    c = ep.meta["extraction_report"]["counters"]
    assert c["out_of_order_stamps:/hdas/feedback_arm_right"] > 100
    assert c["zero_stamps:/hdas/feedback_arm_left"] == 3
    # sorting restores the same signal; the zero-stamped samples fell back to their receive time
    # (0.5 ms later), which only moves the first frame slightly
    np.testing.assert_allclose(ep.state[1:], ref.state[1:], atol=1e-6)
    np.testing.assert_allclose(ep.state[0], ref.state[0], atol=1e-3)


def test_short_camera_gap_is_filled_and_counted_long_gap_is_an_error(tmp_path):
    p = write_synthetic_episode(tmp_path / "g.mcap", defects=Defects(camera_gap=("wrist_left", 1.0, 1.4)), **SMALL).path
    ep = extract_episode(p)
    c = ep.meta["extraction_report"]["counters"]
    assert c["gap_frames_filled:wrist_left"] >= 3
    k = int(1.25 * 15)
    assert decode_frame_index(ep.images["wrist_left"][k]) < 30  # an old frame (before 1.0 s) is held
    q = write_synthetic_episode(tmp_path / "G.mcap", defects=Defects(camera_gap=("head", 1.0, 2.2)), **SMALL).path
    with pytest.raises(ExtractionError, match="camera 'head' has no frame for more than 0.50 s"):
        plan_episode(q)
    assert len(plan_episode(q, ExtractionConfig(max_gap_fill_s=2.0))) > 40


def test_corrupt_jpeg_is_replaced_and_counted(tmp_path):
    p = write_synthetic_episode(tmp_path / "j.mcap", defects=Defects(corrupt_jpeg=("head:20", "head:21")), **SMALL).path
    ep = extract_episode(p)
    c = ep.meta["extraction_report"]["counters"]
    assert c["corrupt_jpeg:" + CAMERA_TOPICS["head"]] == 2
    picked = [decode_frame_index(ep.images["head"][k]) for k in range(len(ep))]
    assert 20 not in picked and 21 not in picked and len(ep) >= 43


def test_clock_mismatch_and_missing_instruction(tmp_path):
    p = write_synthetic_episode(tmp_path / "c.mcap", defects=Defects(camera_clock_offset_s=5.0), **SMALL).path
    with pytest.raises(ExtractionError, match="stamp_source='log_time'"):
        plan_episode(p)
    assert len(plan_episode(p, ExtractionConfig(stamp_source="log_time"))) > 40
    q = write_synthetic_episode(tmp_path / "i.mcap", defects=Defects(no_instruction=True), **SMALL).path
    with pytest.raises(ExtractionError, match="no instruction"):
        plan_episode(q)
    assert plan_episode(q, ExtractionConfig(instruction="stack the cups")).instruction == "stack the cups"


def test_truncated_file_extracts_what_survived_with_a_note(tmp_path, clean):
    se, ref = clean
    data = se.path.read_bytes()
    t = tmp_path / "t.mcap"
    t.write_bytes(data[: int(len(data) * 0.6)])
    ep = extract_episode(t)
    assert 0 < len(ep) < len(ref)
    assert any("damaged file" in n for n in ep.meta["extraction_report"]["notes"])
    np.testing.assert_allclose(ep.state, ref.state[: len(ep)], atol=1e-6)


def test_bad_feedback_message_is_counted_not_fatal(tmp_path):
    from atomvla_core.data import cdr
    from atomvla_core.data.mcap_writer import McapEpisodeWriter

    src = write_synthetic_episode(tmp_path / "s.mcap", **SMALL).path
    from atomvla_core.data.mcap_reader import BagReader

    r = BagReader(src)
    out = tmp_path / "b.mcap"
    bad = 0
    with McapEpisodeWriter(out) as w:
        for ch in r.channels.values():
            w.add_topic(ch.topic, ch.type_name)
        for i, m in enumerate(r.iter_messages()):
            data = m.data
            if m.topic == feedback_gripper("left") and i % 50 == 0:
                data = cdr.encode_joint_state(cdr.header_stamp_ns(m.data), [])  # empty position
                bad += 1
            elif m.topic == feedback_gripper("left") and i % 50 == 25:
                data = cdr.encode_joint_state(cdr.header_stamp_ns(m.data), [float("nan")])
                bad += 1
            w.write(m.topic, data, m.log_time_ns)
    ep = extract_episode(out)
    assert ep.meta["extraction_report"]["counters"]["bad_messages:" + feedback_gripper("left")] == bad > 2
    assert len(ep) > 40 and np.all(np.isfinite(ep.state))
