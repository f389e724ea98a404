"""JPEG -> RGB at the model resolution, fast.

libjpeg-turbo (simplejpeg) can decode at 1/2, 1/4 or 1/8 scale for almost the cost of the smaller
image; we ask for the smallest scale whose sides are both still >= the target size, then resize
the rest of the way with the policy's own resize (model/image_resize.py: the same filter as training). A 1280x720 frame for a 224x224 model input thus
decodes at 640x360 (both sides >= 224) and is resized from there. Anything that is not a
decodable JPEG raises ImageDecodeError with the reason.
"""
from __future__ import annotations

import numpy as np
import simplejpeg

from atomvla_core.model.image_resize import resize_to_model


class ImageDecodeError(ValueError):
    pass


def decode_jpeg_resized(data: bytes, width: int, height: int) -> np.ndarray:
    """Decode a JPEG to an (height, width, 3) uint8 RGB array (aspect ratio not preserved: the
    model sees the full field of view, as it did in training)."""
    if width <= 0 or height <= 0:
        raise ValueError(f"target size must be positive, got {width}x{height}")
    buf = bytes(data)
    if len(buf) < 4 or buf[:2] != b"\xff\xd8":
        raise ImageDecodeError(f"not a JPEG (starts with {buf[:4].hex() or 'nothing'}, {len(buf)} bytes)")
    try:
        src_h, src_w, _, _ = simplejpeg.decode_jpeg_header(buf)
        img = simplejpeg.decode_jpeg(buf, colorspace="RGB", min_width=min(width, src_w), min_height=min(height, src_h))
    except (ValueError, RuntimeError) as e:  # simplejpeg raises ValueError on corrupt data
        raise ImageDecodeError(f"corrupt JPEG: {e}") from e
    if img.shape[0] != height or img.shape[1] != width:
        img = resize_to_model(img, width, height)
    return np.ascontiguousarray(img)
