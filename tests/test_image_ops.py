"""resize_rgb: the one resize between the camera and every model (datasets and run time alike)."""
import numpy as np
import pytest

from lcb_ros.image_ops import resize_rgb


@pytest.mark.parametrize("factor", [2, 4])
def test_an_integer_downscale_is_the_rounded_mean_of_each_block(factor):
    rng = np.random.default_rng(factor)
    rgb = rng.integers(0, 256, (36 * factor, 64 * factor, 3), dtype=np.uint8)
    out = resize_rgb(rgb, 64, 36)
    blocks = rgb.astype(np.float64).reshape(36, factor, 64, factor, 3).mean(axis=(1, 3))
    assert out.shape == (36, 64, 3) and out.dtype == np.uint8
    assert np.abs(out - blocks).max() <= 0.5 + 1e-9


def test_other_sizes_are_area_averaged_and_the_same_size_is_returned_as_is():
    rgb = np.zeros((180, 320, 3), np.uint8)
    rgb[:, 160:] = 200                       # left half black, right half grey
    out = resize_rgb(rgb, 100, 60)           # 3.2x: not an integer factor
    assert out.shape == (60, 100, 3)
    assert out[:, :49].max() == 0 and out[:, 51:].min() == 200 and 0 < out[0, 50, 0] <= 200
    assert resize_rgb(rgb, 320, 180) is rgb


@pytest.mark.parametrize("bad", [np.zeros((10, 10), np.uint8), np.zeros((10, 10, 4), np.uint8),
                                 np.zeros((10, 10, 3), np.float32)])
def test_bad_images_are_refused_naming_the_shape_and_dtype(bad):
    with pytest.raises(ValueError, match=str(bad.shape).replace("(", r"\(").replace(")", r"\)")):
        resize_rgb(bad, 5, 5)
