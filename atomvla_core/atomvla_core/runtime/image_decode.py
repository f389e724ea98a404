"""JPEG -> RGB at the model resolution, exactly as training resized it.

The frame is decoded at full size and resized with the policy's own resize
(model/image_resize.py), the pixels training and in-process inference produce for the same frame.
libjpeg-turbo's DCT-domain scaled decode (M/8 scales) would be faster but is a different filter:
on a 320x180 frame for a 160x96 input it decoded at 200x113 and 0.4 % of the pixels then differed
from training's, at the cube's edges. Anything that is not a decodable JPEG raises
ImageDecodeError with the reason.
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
        simplejpeg.decode_jpeg_header(buf)  # cheap validity check before the full decode
        img = simplejpeg.decode_jpeg(buf, colorspace="RGB")
    except (ValueError, RuntimeError) as e:  # simplejpeg raises ValueError on corrupt data
        raise ImageDecodeError(f"corrupt JPEG: {e}") from e
    if img.shape[0] != height or img.shape[1] != width:
        img = resize_to_model(img, width, height)
    return np.ascontiguousarray(img)
