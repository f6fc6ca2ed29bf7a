"""geometry/camera.py: depth <-> disparity, scaling of intrinsics, (un)projection."""

import numpy as np
import pytest

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import (
    StereoCalibration,
    depth_from_disparity,
    disparity_from_depth,
    project,
    unproject,
)

CALIB = StereoCalibration(fx=100.0, fy=90.0, cx=20.0, cy=15.0, baseline_m=0.5)


def test_depth_from_disparity_hand_values_and_invalid():
    # fx * b = 50: d = 10 -> 5 m, d = 25 -> 2 m; 0, negative, NaN, inf are invalid -> 0.
    d = np.array([[10.0, 25.0, 0.0], [-3.0, np.nan, np.inf]])
    z = depth_from_disparity(d, CALIB)
    assert z.dtype == np.float32
    np.testing.assert_array_equal(z, np.array([[5.0, 2.0, 0.0], [0.0, 0.0, 0.0]], dtype=np.float32))


def test_depth_disparity_inverse_pair():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 200.0, size=(4, 6))
    d[0, 0] = 0.0
    back = disparity_from_depth(depth_from_disparity(d, CALIB), CALIB)
    np.testing.assert_allclose(back, d, rtol=1e-6)
    assert back[0, 0] == 0.0


def test_scaled_moves_principal_point_with_pixel_centres():
    # Halving a 40-wide image: pixel centres 0,1 -> 0.25 ... the centre 20 -> (20.5 * 0.5) - 0.5 = 9.75.
    half = CALIB.scaled(0.5)
    assert (half.fx, half.fy, half.cx, half.cy, half.baseline_m) == (50.0, 45.0, 9.75, 7.25, 0.5)
    both = CALIB.scaled(2.0, 3.0)
    assert (both.fx, both.fy, both.cx, both.cy) == (200.0, 270.0, 40.5, 46.0)
    # The image centre of a W-wide image, (W - 1) / 2, stays the image centre after resizing.
    centred = StereoCalibration(10.0, 10.0, (40 - 1) / 2, (30 - 1) / 2, 1.0).scaled(0.25)
    assert centred.cx == pytest.approx((10 - 1) / 2) and centred.cy == pytest.approx((7.5 - 1) / 2)


def test_unproject_then_project_is_identity():
    rng = np.random.default_rng(1)
    depth = rng.uniform(1.0, 20.0, size=(5, 7))
    pts = unproject(depth, CALIB.K)
    assert pts.shape == (5, 7, 3)
    np.testing.assert_allclose(pts[..., 2], depth)
    xy, z = project(pts, CALIB.K)
    ys, xs = np.mgrid[0:5, 0:7]
    np.testing.assert_allclose(xy[..., 0], xs, atol=1e-9)
    np.testing.assert_allclose(xy[..., 1], ys, atol=1e-9)
    np.testing.assert_allclose(z, depth)


def test_unproject_hand_value_and_project_behind_camera():
    depth = np.full((2, 3), 2.0)
    pts = unproject(depth, StereoCalibration(2.0, 4.0, 1.0, 0.0, 1.0).K)
    # pixel (x=2, y=1): X = (2 - 1) / 2 * 2 = 1, Y = (1 - 0) / 4 * 2 = 0.5
    np.testing.assert_allclose(pts[1, 2], [1.0, 0.5, 2.0])
    xy, _ = project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]), CALIB.K)
    assert np.all(np.isnan(xy[0])) and np.allclose(xy[1], [20.0, 15.0])


def test_calibration_rejects_bad_values_and_accepts_numpy_scalars():
    with pytest.raises(InputError, match="baseline must be positive"):
        StereoCalibration(1.0, 1.0, 0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="focal length"):
        StereoCalibration(-1.0, 1.0, 0.0, 0.0, 1.0)
    with pytest.raises(InputError, match="cx must be a finite number"):
        StereoCalibration(1.0, 1.0, float("nan"), 0.0, 1.0)
    c = StereoCalibration(np.float32(2.5), np.float64(2.0), np.int64(3), 4, 0.25)
    assert type(c.fx) is float and c.to_dict() == {"fx": 2.5, "fy": 2.0, "cx": 3.0, "cy": 4.0, "baseline_m": 0.25}
