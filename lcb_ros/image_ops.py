"""Image preprocessing shared by dataset writing and policy inference.

One function on both sides, so a frame stored in a dataset and a frame arriving on the camera
topic reach the policy through exactly the same arithmetic.
"""
from __future__ import annotations

import numpy as np
from PIL import Image


def resize_rgb(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Box-filter (area) resize of an (H, W, 3) uint8 image to (height, width, 3) uint8."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got shape {rgb.shape} dtype {rgb.dtype}")
    if rgb.shape[0] == height and rgb.shape[1] == width:
        return rgb
    return np.asarray(Image.fromarray(rgb).resize((width, height), Image.BOX))
