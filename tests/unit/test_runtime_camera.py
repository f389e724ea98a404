"""Camera ingest core: scaled JPEG decode + resize, and head-stamp synchronisation."""

from __future__ import annotations

import numpy as np
import pytest
import simplejpeg
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.runtime.frame_sync import FrameSynchronizer, SyncConfig
from atomvla_core.runtime.image_decode import ImageDecodeError, decode_jpeg_resized


def _jpeg(h: int, w: int) -> tuple[bytes, np.ndarray]:
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([x * 255 // max(w - 1, 1), y * 255 // max(h - 1, 1), np.full_like(x, 128)], -1).astype(np.uint8)
    return simplejpeg.encode_jpeg(img, quality=95, colorspace="RGB"), img


@pytest.mark.parametrize("src,dst", [((720, 1280), (224, 224)), ((360, 640), (112, 160)), ((100, 80), (120, 160))])
def test_decode_resizes_to_the_model_size_and_keeps_content(src, dst):
    data, img = _jpeg(*src)
    out = decode_jpeg_resized(data, width=dst[1], height=dst[0])
    assert out.shape == (dst[0], dst[1], 3) and out.dtype == np.uint8
    # gradients survive: left->right red ramp, top->bottom green ramp
    assert out[:, -1, 0].mean() - out[:, 0, 0].mean() > 200
    assert out[-1, :, 1].mean() - out[0, :, 1].mean() > 200


@pytest.mark.parametrize("bad", [b"", b"\x89PNG\r\n", b"\xff\xd8\xff\xe0garbage-that-is-not-a-jpeg"])
def test_corrupt_input_raises_a_specific_error(bad):
    with pytest.raises(ImageDecodeError):
        decode_jpeg_resized(bad, 64, 64)


def test_truncated_jpeg_raises_or_decodes_to_the_right_shape():
    data, _ = _jpeg(360, 640)
    try:
        out = decode_jpeg_resized(data[: len(data) // 2], 64, 64)
    except ImageDecodeError:
        return
    assert out.shape == (64, 64, 3)  # libjpeg-turbo may pad a truncated scan: still never a crash


def test_sync_matches_on_the_head_stamp():
    s: FrameSynchronizer[str] = FrameSynchronizer(SyncConfig(max_skew=0.02))
    assert s.add("wrist_left", 1.005, "L1", now=1.01) == []
    assert s.add("wrist_right", 0.995, "R1", now=1.01) == []
    sets = s.add("head", 1.0, "H1", now=1.02)
    assert sets == [(1.0, {"head": "H1", "wrist_left": "L1", "wrist_right": "R1"})]


def test_head_waits_briefly_for_a_later_partner_then_drops():
    s: FrameSynchronizer[str] = FrameSynchronizer(SyncConfig(max_skew=0.02, wait_for_partners=0.05))
    s.add("wrist_left", 0.99, "L", now=1.0)
    assert s.add("head", 1.0, "H", now=1.0) == []  # wrist_right not there yet: wait
    assert s.add("wrist_right", 1.01, "R", now=1.02) == [(1.0, {"head": "H", "wrist_left": "L", "wrist_right": "R"})]
    s.add("head", 2.0, "H2", now=2.0)
    assert s.poll(now=2.2) == [] and s.counts["dropped_no_partner"] == 1


def test_old_head_frames_are_dropped():
    s: FrameSynchronizer[str] = FrameSynchronizer(SyncConfig(cameras=("head",), max_age=0.1))
    assert s.add("head", 1.0, "H", now=1.5) == []
    assert s.counts["dropped_too_old"] == 1


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["head", "wrist_left", "wrist_right"]), st.floats(0, 5)), max_size=60))
def test_emitted_sets_respect_skew_and_are_monotonic(events):
    cfg = SyncConfig(max_skew=0.03, max_age=0.5)
    s: FrameSynchronizer[float] = FrameSynchronizer(cfg)
    emitted = []
    now = 0.0
    for cam, stamp in events:
        now = max(now, stamp) + 0.01
        emitted += s.add(cam, stamp, stamp, now=now)
    emitted += s.poll(now + 1.0)
    stamps = [t for t, _ in emitted]
    assert stamps == sorted(stamps)
    for t, frames in emitted:
        assert frames["head"] == t
        assert all(abs(v - t) <= cfg.max_skew for v in frames.values())


# ---- ObservationBuffer (policy input assembly)
from atomvla_core.runtime.observation import Observation, ObservationBuffer  # noqa: E402


def test_observation_needs_a_complete_fresh_set_state_and_instruction():
    b = ObservationBuffer(("head", "wrist_left"), max_frame_age=0.3, max_state_age=0.1)
    img = np.zeros((4, 4, 3), np.uint8)
    assert "instruction" in b.snapshot(1.0)
    b.instruction = "put the red cube into the bowl"
    b.add_image("head", 1.0, img)
    assert "complete" in b.snapshot(1.0)
    b.add_image("wrist_left", 1.0, img + 1)
    assert "feedback" in b.snapshot(1.05)
    b.set_state(np.zeros(14), now=1.05)
    obs = b.snapshot(1.1)
    assert isinstance(obs, Observation) and obs.stamp == 1.0 and obs.images["wrist_left"][0, 0, 0] == 1
    assert "newer" in b.snapshot(1.1, newer_than=1.0)  # the same frames again: wait for new ones
    assert "stale" in b.snapshot(1.5)
    with pytest.raises(ValueError):
        b.set_state(np.full(14, np.nan), now=1.2)


def test_an_older_set_completing_late_does_not_replace_a_newer_one():
    b = ObservationBuffer(("head", "wrist_left"))
    b.instruction, img = "x", np.zeros((2, 2, 3), np.uint8)
    b.add_image("head", 1.0, img)
    b.add_image("head", 2.0, img)
    b.add_image("wrist_left", 2.0, img)
    b.add_image("wrist_left", 1.0, img)  # completes the 1.0 set after the 2.0 one
    b.set_state(np.zeros(14), now=2.0)
    assert b.snapshot(2.1).stamp == 2.0
    assert b.newest_stamp == 2.0  # what policy_node compares to tell a new set arrived


def test_newest_stamp_is_none_until_a_set_is_complete_and_after_clear():
    b = ObservationBuffer(("head", "wrist_left"))
    img = np.zeros((2, 2, 3), np.uint8)
    assert b.newest_stamp is None
    b.add_image("head", 1.0, img)
    assert b.newest_stamp is None  # half a set
    b.add_image("wrist_left", 1.0, img)
    assert b.newest_stamp == 1.0
    b.clear(not_before=2.0)
    assert b.newest_stamp is None


def test_clear_forgets_the_episode_and_ignores_frames_rendered_before_the_reset():
    b = ObservationBuffer(("head",))
    img = np.zeros((2, 2, 3), np.uint8)
    b.instruction, b.subtask = "x", "pick"
    b.add_image("head", 1.0, img)
    b.set_state(np.zeros(14), now=1.0)
    assert isinstance(b.snapshot(1.05), Observation)
    b.clear(not_before=2.0)
    assert "instruction" in b.snapshot(2.1) and b.subtask == ""
    b.instruction = "x"
    b.add_image("head", 1.9, img + 1)  # in transit from the previous episode: dropped
    assert "complete" in b.snapshot(2.1)
    b.add_image("head", 2.05, img + 2)
    assert "feedback" in b.snapshot(2.1)  # the old state went too
    b.set_state(np.ones(14), now=2.1)
    obs = b.snapshot(2.1)
    assert obs.stamp == 2.05 and obs.images["head"][0, 0, 0] == 2
