"""Frame and disparity resizing (``tcstereo_cli/resize.py``), against values worked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.resize import resize_disparity, resize_image, scaled_size


def test_scaled_size_rounds_and_keeps_a_pixel():
    assert scaled_size((240, 320), 2.0) == (480, 640)
    assert scaled_size((375, 1242), 0.5) == (188, 621)  # 187.5 rounds to even, 621 exact
    assert scaled_size((3, 3), 0.01) == (1, 1)


def test_enlarging_a_disparity_row_interpolates_and_rescales():
    # [2, 4] px at 2 columns -> 4 columns. Centres map x' -> (x' + 0.5) / 2 - 0.5 =
    # -0.25, 0.25, 0.75, 1.25 (clamped at the ends): 2, 2.5, 3.5, 4 px of the small map,
    # times 2 for the finer pixels: 4, 5, 7, 8.
    out = resize_disparity(np.array([[2.0, 4.0]], np.float32), (1, 4))
    assert out.dtype == np.float32
    assert np.allclose(out, [[4.0, 5.0, 7.0, 8.0]])


def test_shrinking_a_disparity_map_averages_blocks_and_rescales():
    disp = np.array([[10.0, 12.0, 20.0, 20.0], [14.0, 16.0, 20.0, 24.0]], np.float32)
    # 2x2 means 13 and 21, halved for the coarser pixels.
    assert np.allclose(resize_disparity(disp, (1, 2)), [[6.5, 10.5]])


def test_same_size_is_returned_unchanged():
    img = np.arange(24, dtype=np.uint8).reshape(2, 4, 3)
    assert resize_image(img, (2, 4)) is img
    disp = np.ones((2, 4), np.float32)
    assert resize_disparity(disp, (2, 4)) is disp
    with pytest.raises(ValueError, match=r"\[H, W\]"):
        resize_disparity(np.ones((2, 4, 1), np.float32), (4, 8))


def test_resized_image_and_scaled_calibration_agree_on_a_point():
    # A bright dot at (x, y) = (5, 3) in a 12x8 frame; the frame doubled. The calibration's
    # principal point moves like every pixel centre, so the dot keeps its normalised ray.
    img = np.zeros((8, 12), np.float32)
    img[3, 5] = 1.0
    big = resize_image(img, (16, 24))
    ys, xs = np.nonzero(big == big.max())
    x_big, y_big = xs.mean(), ys.mean()
    assert (x_big, y_big) == (10.5, 6.5)  # (x + 0.5) * 2 - 0.5
    calib = StereoCalibration(10.0, 10.0, 5.5, 3.5, 0.1)
    scaled = calib.scaled(2.0)
    assert (x_big - scaled.cx) / scaled.fx == pytest.approx((5 - calib.cx) / calib.fx)
    assert (y_big - scaled.cy) / scaled.fy == pytest.approx((3 - calib.cy) / calib.fy)
