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


@pytest.mark.parametrize(("values", "message"), [
    ((1e308, 100.0, 50.0, 40.0, 0.2), "fx 1e+308 px is beyond any camera (at most 1e+07 px in magnitude)"),
    ((100.0, 2e7, 50.0, 40.0, 0.2), "fy 2e+07 px is beyond any camera"),
    ((100.0, 100.0, -1e8, 40.0, 0.2), "cx -1e+08 px is beyond any camera"),
    ((100.0, 100.0, 50.0, 1e300, 0.2), "cy 1e+300 px is beyond any camera"),
    ((100.0, 100.0, 50.0, 40.0, 1e-300), "baseline 1e-300 m is beyond any stereo rig (1e-06 to 100000 m)"),
    ((100.0, 100.0, 50.0, 40.0, 1e6), "baseline 1e+06 m is beyond any stereo rig"),
])
def test_calibration_refuses_values_beyond_any_camera(values, message):
    """fx = 1e308 was taken: depth overflowed float32 (a numpy warning) and came out all 0, exit 0."""
    with pytest.raises(InputError) as err:
        StereoCalibration(*values)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_calibration_bounds_leave_room_for_real_and_misread_rigs():
    """The refusal lies far beyond what calibration_fit warns about (a baseline in mm read as m)."""
    StereoCalibration(5e6, 5e6, -9e6, 9e6, 1e5)
    StereoCalibration(1.0, 1.0, 0.0, 0.0, 1e-6)
    StereoCalibration(718.856, 718.856, 607.19, 185.22, 537.0)  # KITTI's baseline in millimetres: warned, not refused


def test_depth_and_disparity_never_overflow():
    """A disparity too small for its depth to fit a float32 map is invalid (0), with no numpy warning."""
    extreme = StereoCalibration(1e7, 1e7, 0.0, 0.0, 1e5)
    d = np.array([1e-30, 1e-300, 5e-324, 1e-20, 1e3], dtype=np.float64)
    with np.errstate(all="raise"):
        z = depth_from_disparity(d, extreme)
        back = disparity_from_depth(d, extreme)
    assert z.dtype == np.float32 and np.isfinite(z).all() and np.isfinite(back).all()
    np.testing.assert_array_equal(z[:3], 0.0)
    np.testing.assert_allclose(z[3:], [1e32, 1e9], rtol=1e-6)
    np.testing.assert_array_equal(depth_from_disparity(d.astype(np.float32), extreme)[:3], 0.0)
