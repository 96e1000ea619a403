"""Image preprocessing shared by dataset writing and policy inference.

One function on both sides, so a frame stored in a dataset and a frame arriving on the camera
topic reach the policy through exactly the same arithmetic.
"""
from __future__ import annotations

import numpy as np
from PIL import Image


def resize_rgb(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """Box-filter (area) resize of an (H, W, 3) uint8 image to (height, width, 3) uint8.

    An integer downscale (320x180 -> 160x90) is the exact mean of each f x f block, rounded once
    (Image.reduce: a third of the time of the general two-pass filter, which the policy pays every
    control step); other sizes use the two-pass box filter. The two agree to 1 grey level.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got shape {rgb.shape} dtype {rgb.dtype}")
    h, w = rgb.shape[:2]
    if h == height and w == width:
        return rgb
    if width > 0 and height > 0 and w % width == 0 and h % height == 0 and w // width == h // height:
        return np.asarray(Image.fromarray(rgb).reduce(w // width))
    return np.asarray(Image.fromarray(rgb).resize((width, height), Image.BOX))
