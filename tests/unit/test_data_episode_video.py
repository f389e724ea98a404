"""Contact sheet and mp4 of a recorded camera, read from a small synthetic MCAP."""

from __future__ import annotations

from pathlib import Path

import av
import numpy as np
import pytest

from atomvla_core.data import cdr
from atomvla_core.data.episode_video import (
    SUBTASK_TOPIC,
    EpisodeVideoError,
    read_camera_frames,
    write_camera_video,
    write_contact_sheet,
    write_episode_media,
)
from atomvla_core.data.mcap_writer import McapEpisodeWriter
from atomvla_core.data.recording_topics import CAMERA_TOPICS

NS = 1_000_000_000
T0 = 1_700_000_000 * NS


def _episode(path: Path, n: int = 30, hz: float = 10.0, size=(96, 64)) -> Path:
    """Head frames whose red channel encodes the frame index; subtask switches at 1.5 s."""
    import simplejpeg

    w, h = size
    with McapEpisodeWriter(path) as wr:
        wr.add_topic(CAMERA_TOPICS["head"], "sensor_msgs/msg/CompressedImage")
        wr.add_topic(SUBTASK_TOPIC, "std_msgs/msg/String")
        wr.write(SUBTASK_TOPIC, cdr.encode_string("pick up the cube"), T0)
        for i in range(n):
            img = np.zeros((h, w, 3), np.uint8)
            img[..., 0] = i * 8
            t = T0 + int(i / hz * NS)
            wr.write(
                CAMERA_TOPICS["head"], cdr.encode_compressed_image(t, simplejpeg.encode_jpeg(img, quality=95)), t + 1000
            )
            if i == 15:
                wr.write(SUBTASK_TOPIC, cdr.encode_string("place it in the bowl"), t + 2000)
    return path


def test_frames_and_subtask_labels_follow_the_recording(tmp_path):
    fr = read_camera_frames(_episode(tmp_path / "ep.mcap"))
    assert len(fr.jpegs) == 30 and np.all(np.diff(fr.stamps_s) > 0)
    assert fr.subtask_at(0) == "pick up the cube" and fr.subtask_at(14) == "pick up the cube"
    assert fr.subtask_at(16) == "place it in the bowl"


def test_contact_sheet_is_a_grid_of_evenly_spaced_frames(tmp_path):
    from PIL import Image

    out = write_contact_sheet(_episode(tmp_path / "ep.mcap"), tmp_path / "sheet.png", rows=2, cols=3, tile_width=96)
    sheet = np.asarray(Image.open(out).convert("RGB"))
    label_h, th = 18, 64
    assert sheet.shape == (2 * (th + label_h), 3 * 96, 3)
    # tile k shows frame round(k * 29 / 5): its red level is 8 x that index (JPEG: +-6)
    for k in range(6):
        r, c = divmod(k, 3)
        red = sheet[r * (th + label_h) + label_h + th // 2, c * 96 + 48, 0]
        assert abs(int(red) - 8 * round(k * 29 / 5)) <= 6, (k, red)
    # labels are drawn (dark pixels in the white label band)
    assert (sheet[:label_h, :96] < 128).any()


def test_mp4_has_every_frame_at_the_recorded_rate(tmp_path):
    out = write_camera_video(_episode(tmp_path / "ep.mcap"), tmp_path / "ep.mp4")
    with av.open(str(out)) as c:
        s = c.streams.video[0]
        frames = list(c.decode(s))
        assert (s.codec_context.width, s.codec_context.height) == (96, 64)
        assert len(frames) == 30
        assert float(frames[-1].time) == pytest.approx(2.9, abs=0.02)


def test_media_lands_next_to_the_mcap_and_missing_camera_is_named(tmp_path):
    ep = _episode(tmp_path / "ep.mcap", n=8)
    media = write_episode_media(ep)
    assert media["contact_sheet"] == tmp_path / "ep_head_sheet.png" and media["contact_sheet"].is_file()
    with pytest.raises(EpisodeVideoError, match="wrist_left"):
        write_contact_sheet(ep, tmp_path / "x.png", camera="wrist_left")
