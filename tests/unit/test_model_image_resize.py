"""Training, in-process inference and ROS camera ingest resize a frame to the same pixels."""

import numpy as np
import simplejpeg
from hypothesis import given, settings
from hypothesis import strategies as st

from atomvla_core.model.config import get_policy_config
from atomvla_core.model.image_resize import resize_to_model
from atomvla_core.model.processor import PolicyProcessor
from atomvla_core.runtime.image_decode import decode_jpeg_resized
from atomvla_core.train.datasets import _resize_frames


def _frame(seed: int, w: int = 320, h: int = 180) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = rng.integers(0, 255, 3)
    x, y = rng.integers(0, w - 12), rng.integers(0, h - 12)
    img[y : y + 10, x : x + 10] = (220, 20, 20)  # a small "cube": the detail a filter change would blur differently
    return img


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_camera_ingest_processor_and_dataset_loader_agree(seed):
    frame = _frame(seed)
    jpeg = simplejpeg.encode_jpeg(frame, quality=90)
    decoded = simplejpeg.decode_jpeg(jpeg, colorspace="RGB")
    cfg = get_policy_config("demo").backbone
    h, w = cfg.image_size
    ros = decode_jpeg_resized(jpeg, w, h)
    proc = PolicyProcessor.for_config(cfg).resize(decoded, "head")
    train = _resize_frames(decoded[None], (h, w))[0]
    assert ros.shape == (h, w, 3)
    np.testing.assert_array_equal(ros, proc)
    np.testing.assert_array_equal(proc, train)
    assert not np.array_equal(ros, np.zeros_like(ros))


def test_resize_is_bicubic_not_bilinear():
    frame = _frame(3)
    from PIL import Image

    bilinear = np.asarray(Image.fromarray(frame).resize((160, 96), Image.BILINEAR))
    assert not np.array_equal(resize_to_model(frame, 160, 96), bilinear)
    assert resize_to_model(frame, 320, 180) is frame  # already the model size: untouched
