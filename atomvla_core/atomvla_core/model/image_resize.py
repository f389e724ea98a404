"""The one resize from a camera frame to the policy's input resolution.

Training (dataset load), in-process inference (PolicyProcessor) and ROS camera ingest
(runtime.image_decode) must produce the same pixels for the same frame, or the policy sees at run
time images it never saw in training: one function, Pillow bicubic (antialiased when shrinking),
aspect ratio not preserved (the model sees the camera's full field of view).
"""

from __future__ import annotations

import numpy as np
from PIL import Image

RESAMPLE = Image.Resampling.BICUBIC


def resize_to_model(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (height, width, 3) uint8; returned as is when already that size."""
    if image.shape[0] == height and image.shape[1] == width:
        return image
    return np.asarray(Image.fromarray(image).resize((width, height), RESAMPLE))
