"""geometry/rectify.py: a rectified rig against hand values, and rendered raw views against ray geometry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from dataclasses import replace

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import invert_pose, make_pose
from tcstereo_cli.geometry.rectify import StereoRig, coverage_warnings, rectify_rig

K = np.array([[300.0, 0.0, 159.5], [0.0, 300.0, 119.5], [0.0, 0.0, 1.0]])


def rot(axis: str, deg: float) -> np.ndarray:
    return cv2.Rodrigues(np.radians(deg) * np.eye(3)["xyz".index(axis)])[0]


def test_an_already_rectified_rig_is_left_as_it_is() -> None:
    rig = StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.1, 0.0, 0.0]))
    rect = rectify_rig(rig, (240, 320))
    c = rect.calibration
    assert (c.fx, c.fy, c.cx, c.cy) == pytest.approx((300.0, 300.0, 159.5, 119.5), abs=1e-6)
    assert c.baseline_m == pytest.approx(0.1)
    np.testing.assert_allclose(rect.R1, np.eye(3), atol=1e-12)
    ys, xs = np.mgrid[0:240, 0:320].astype(np.float32)
    for mx, my in rect.maps:  # every rectified pixel samples the raw pixel it sits on
        np.testing.assert_allclose(mx, xs, atol=1e-3)
        np.testing.assert_allclose(my, ys, atol=1e-3)
    img = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    assert np.abs(rect.remap(img, "left").astype(int) - img).max() <= 1


def _texture() -> np.ndarray:
    rng = np.random.default_rng(3)
    noise = rng.uniform(0, 255, (600, 600)).astype(np.float32)
    return cv2.GaussianBlur(noise, (0, 0), 2.0) * 3.0 - 255.0


def _fisheye_ideal(K_: np.ndarray, D: np.ndarray, pix: np.ndarray) -> np.ndarray:
    """``[N, 2]`` ideal (pinhole) coordinates of raw pixels ``[N, 2]`` of an equidistant lens, worked
    here rather than by OpenCV: the distorted radius is ``theta_d = theta (1 + k1 theta^2 + k2 theta^4
    + k3 theta^6 + k4 theta^8)``, solved for the ray's angle ``theta`` by Newton's method."""
    xd = (pix[:, 0] - K_[0, 2]) / K_[0, 0]
    yd = (pix[:, 1] - K_[1, 2]) / K_[1, 1]
    rd = np.hypot(xd, yd)
    theta = rd.copy()
    for _ in range(20):
        t2 = theta * theta
        poly = 1 + t2 * (D[0] + t2 * (D[1] + t2 * (D[2] + t2 * D[3])))
        dpoly = 1 + t2 * (3 * D[0] + t2 * (5 * D[1] + t2 * (7 * D[2] + t2 * 9 * D[3])))
        theta -= (theta * poly - rd) / dpoly
    scale = np.where(rd > 1e-12, np.tan(theta) / np.maximum(rd, 1e-12), 1.0)
    return np.stack([xd * scale, yd * scale], -1)


def _render(K_: np.ndarray, D: np.ndarray, R: np.ndarray, t: np.ndarray, z0: float, tex: np.ndarray,
            lens: str = "pinhole", half_extent: float = 1.5) -> np.ndarray:
    """``[240, 320]`` image of a camera ``X_cam = R X_left + t`` (intrinsics ``K_``, distortion ``D``)
    looking at a textured plane ``Z_left = z0`` (``2 half_extent`` m square, centred): each pixel's
    ray, undistorted by OpenCV's model (``pinhole``) or :func:`_fisheye_ideal`'s (``fisheye``), is
    intersected with the plane."""
    ys, xs = np.mgrid[0:240, 0:320].astype(np.float64)
    pix = np.stack([xs.ravel(), ys.ravel()], -1)
    if lens == "fisheye":
        ideal = _fisheye_ideal(K_, D, pix)
    else:
        ideal = cv2.undistortPoints(pix.reshape(-1, 1, 2), K_, D).reshape(-1, 2)
    ray = R.T @ np.concatenate([ideal, np.ones((len(ideal), 1))], 1).T  # [3, N] in left coordinates
    origin = -R.T @ t
    s = (z0 - origin[2]) / ray[2]
    P = origin[:, None] + s * ray
    u = ((P[0] + half_extent) / (2 * half_extent) * (tex.shape[1] - 1)).reshape(240, 320).astype(np.float32)
    v = ((P[1] + half_extent) / (2 * half_extent) * (tex.shape[0] - 1)).reshape(240, 320).astype(np.float32)
    return np.clip(cv2.remap(tex, u, v, cv2.INTER_CUBIC), 0, 255).astype(np.uint8)


def _raw_rig() -> tuple[StereoRig, float]:
    """A rig whose right camera is turned 2 deg in yaw and 0.5 deg in roll, offset 3 mm up, with its
    own focal length and principal point, both lenses barrel-distorted; and the plane's depth."""
    K2 = np.array([[310.0, 0.0, 162.0], [0.0, 306.0, 117.0], [0.0, 0.0, 1.0]])
    D1, D2 = np.array([-0.05, 0.01, 0.0, 0.0, 0.0]), np.array([-0.04, 0.008, 0.0, 0.0, 0.0])
    return StereoRig(K, D1, K2, D2, rot("y", 2.0) @ rot("z", 0.5), np.array([-0.12, -0.003, 0.002])), 2.0


def _rows_and_disparity(rect, rl: np.ndarray, rr: np.ndarray, z0: float,
                        margin: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Rectified views of the plane ``Z_left = z0``, measured on a grid by Lucas-Kanade (started 1.5 px
    off): ``(row offset, disparity error)`` per tracked point, against the disparity the geometry
    predicts (the rectified left ray of each pixel, back in the raw left frame, meets the plane; its
    depth in the rectified frame gives ``fx * B / Z``)."""
    c = rect.calibration
    ys, xs = np.mgrid[margin:240 - margin:8, margin:320 - margin:8].astype(np.float64)
    pts = np.stack([xs.ravel(), ys.ravel()], -1)
    ray_rect = np.linalg.inv(rect.P1[:, :3]) @ np.concatenate([pts, np.ones((len(pts), 1))], 1).T
    ray_left = rect.R1.T @ ray_rect
    P_left = ray_left * (z0 / ray_left[2])
    d_true = c.fx * c.baseline_m / (rect.R1 @ P_left)[2]
    p0 = pts.astype(np.float32).reshape(-1, 1, 2)
    guess = (pts - np.stack([d_true - 1.5, np.zeros_like(d_true)], -1)).astype(np.float32).reshape(-1, 1, 2)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(rl, rr, p0, guess, winSize=(21, 21), maxLevel=1,
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                         criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    ok = st.ravel() == 1
    assert ok.mean() > 0.95
    dx = (pts[:, 0] - p1.reshape(-1, 2)[:, 0])[ok]
    dy = (p1.reshape(-1, 2)[:, 1] - pts[:, 1])[ok]
    return dy, dx - d_true[ok]


def test_rectified_views_share_rows_and_give_the_plane_s_disparity() -> None:
    rig, z0 = _raw_rig()
    tex = _texture()
    left = _render(rig.K1, rig.D1, np.eye(3), np.zeros(3), z0, tex)
    right = _render(rig.K2, rig.D2, rig.R, rig.T, z0, tex)
    rect = rectify_rig(rig, (240, 320))
    rl, rr = rect.remap(left, "left"), rect.remap(right, "right")
    c = rect.calibration
    assert c.baseline_m == pytest.approx(np.linalg.norm(rig.T), rel=1e-9)
    assert 17.0 < c.fx * c.baseline_m / z0 < 20.0  # the plane's disparity, about

    dy, err = _rows_and_disparity(rect, rl, rr, z0)
    # measured 0.006 / 0.017 px; with the lenses' distortion left in (a rig with D = 0) 0.017 / 0.096
    assert np.median(np.abs(dy)) < 0.012 and np.percentile(np.abs(dy), 95) < 0.05  # rows agree
    assert np.median(np.abs(err)) < 0.02 and np.percentile(np.abs(err), 95) < 0.06  # measured 0.008 / 0.021 px

    # Without rectification the raw views are far from row-aligned (the control).
    pts = np.stack(np.mgrid[40:200:8, 40:280:8][::-1], -1).reshape(-1, 1, 2).astype(np.float32)
    q1, st, _ = cv2.calcOpticalFlowPyrLK(left, right, pts, pts - np.float32([18.5, 0]), winSize=(21, 21), maxLevel=3,
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    raw_dy = (q1 - pts).reshape(-1, 2)[:, 1][st.ravel() == 1]
    assert np.median(np.abs(raw_dy)) > 0.5


def _fisheye_rig() -> tuple[StereoRig, float]:
    """A wide-angle rig (320 px across at f = 110: 80 deg to the side at the edge), its equidistant
    lenses with Kannala-Brandt coefficients of a real lens's size, the right camera turned 1.5 deg in
    yaw, offset 2 mm down; and the plane's depth."""
    K1 = np.array([[110.0, 0.0, 159.5], [0.0, 110.0, 119.5], [0.0, 0.0, 1.0]])
    K2 = np.array([[111.0, 0.0, 161.0], [0.0, 110.5, 118.0], [0.0, 0.0, 1.0]])
    D1, D2 = np.array([-0.01, 0.04, -0.035, 0.006]), np.array([-0.012, 0.042, -0.034, 0.0055])
    return StereoRig(K1, D1, K2, D2, rot("y", 1.5), np.array([-0.12, 0.002, 0.001]), lens_model="fisheye"), 1.5


def test_fisheye_views_are_rectified_to_the_raw_focal_length() -> None:
    rig, z0 = _fisheye_rig()
    tex = cv2.resize(_texture(), (1200, 1200), interpolation=cv2.INTER_CUBIC)
    left = _render(rig.K1, rig.D1, np.eye(3), np.zeros(3), z0, tex, "fisheye", half_extent=4.0)
    right = _render(rig.K2, rig.D2, rig.R, rig.T, z0, tex, "fisheye", half_extent=4.0)
    rect = rectify_rig(rig, (240, 320))
    c = rect.calibration
    # Hand values: the smaller fy, and the left optical axis (turned by R1) on the raw principal point.
    axis = rect.R1[:, 2]
    assert (c.fx, c.fy) == (110.0, 110.0)
    assert (c.cx, c.cy) == pytest.approx((159.5 - 110.0 * axis[0] / axis[2], 119.5 - 110.0 * axis[1] / axis[2]), abs=1e-9)
    assert abs(c.cx - 159.5) > 1.0  # R1 turns the view (half the 1.5 deg), so the check can fail
    assert c.baseline_m == pytest.approx(np.linalg.norm(rig.T), rel=1e-9)
    for mx, my in rect.maps:  # every rectified pixel sees its raw camera's image, well inside it here
        assert 10 < mx.min() and mx.max() < 310 and 5 < my.min() and my.max() < 235

    rl, rr = rect.remap(left, "left"), rect.remap(right, "right")
    dy, err = _rows_and_disparity(rect, rl, rr, z0, margin=24)
    assert np.median(np.abs(dy)) < 0.012 and np.percentile(np.abs(dy), 95) < 0.05  # measured 0.006 / 0.026 px
    assert np.median(np.abs(err)) < 0.02 and np.percentile(np.abs(err), 95) < 0.06  # measured 0.008 / 0.028 px

    # The control: the same lenses without their coefficients (pure equidistant) fail both checks
    # (measured 0.020 / 0.059 px and 0.026 / 0.093 px).
    bare = rectify_rig(replace(rig, D1=np.zeros(4), D2=np.zeros(4)), (240, 320))
    bare_dy, bare_err = _rows_and_disparity(bare, bare.remap(left, "left"), bare.remap(right, "right"), z0, margin=24)
    assert np.percentile(np.abs(bare_dy), 95) > 0.05 and np.median(np.abs(bare_err)) > 0.02


def test_a_narrow_lens_in_the_fisheye_model_gets_a_longer_focal_length_not_black_borders() -> None:
    """A pinhole lens written in the fisheye model (``tan theta``'s series: ``k = 1/3, 2/15, 17/315,
    62/2835``). Facing ahead, its rectified view is its raw view; turned 2 deg, the view at the raw
    focal length would reach past the raw image, so the focal length grows until it does not."""
    tan_series = np.array([1 / 3, 2 / 15, 17 / 315, 62 / 2835])
    ahead = StereoRig(K, tan_series, K, tan_series, np.eye(3), np.array([-0.1, 0.0, 0.0]), lens_model="fisheye")
    rect = rectify_rig(ahead, (240, 320))
    assert rect.calibration.fx == 300.0 and (rect.calibration.cx, rect.calibration.cy) == pytest.approx((159.5, 119.5))
    ys, xs = np.mgrid[0:240, 0:320].astype(np.float32)
    for mx, my in rect.maps:  # the series stops at theta^9: 0.01 px off in the corners (32 deg out)
        assert np.abs(mx - xs).max() < 0.02 and np.abs(my - ys).max() < 0.02

    turned = replace(ahead, R=rot("y", 2.0))
    rect = rectify_rig(turned, (240, 320))
    assert rect.calibration.fx > 305.0
    overshoot = [max(-0.5 - mx.min(), mx.max() - 319.5, -0.5 - my.min(), my.max() - 239.5) for mx, my in rect.maps]
    assert -0.01 < max(overshoot) <= 1e-3  # the view reaches the raw border and stays inside it


def test_poses_cross_between_the_physical_and_the_rectified_camera() -> None:
    rig = StereoRig(K, np.zeros(0), K, np.zeros(0), rot("y", -4.0), np.array([-0.1, 0.0, 0.0]))
    rect = rectify_rig(rig, (240, 320))
    # Hand value: the rectified left camera is turned by R1, so a physical step straight ahead
    # is the step R1 (0, 0, 1) in the rectified camera's frame.
    forward = np.stack([np.eye(4), make_pose(np.eye(3), np.array([0.0, 0.0, 1.0]))])
    T_rect = rect.rectified_poses(forward)
    step = invert_pose(T_rect[0]) @ T_rect[1]
    np.testing.assert_allclose(step[:3, 3], rect.R1 @ [0.0, 0.0, 1.0], atol=1e-12)
    assert abs(step[0, 3]) > 0.03  # R1 is a real turn here (half of the 4 deg), so the check can fail
    # A trajectory estimated in the rectified frame (world = first rectified camera) comes back as
    # the physical camera's (world = first physical camera).
    estimated = invert_pose(T_rect[0]) @ T_rect
    np.testing.assert_allclose(rect.camera_poses(estimated), forward, atol=1e-12)


def test_sizes_scale_the_intrinsics_and_bad_rigs_are_refused() -> None:
    rig = StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([-0.1, 0.0, 0.0]), image_size=(320, 240))
    half = rig.scaled_to((120, 160))
    assert half.K1[0, 0] == 150.0 and half.K1[0, 2] == pytest.approx((159.5 + 0.5) / 2 - 0.5)
    assert half.image_size == (160, 120) and rig.scaled_to((240, 320)) is rig
    assert StereoRig.from_dict(rig.to_dict()).to_dict() == rig.to_dict()
    fisheye = StereoRig(K, np.zeros(4), K, np.zeros(4), np.eye(3), np.array([-0.1, 0.0, 0.0]), lens_model="fisheye")
    assert StereoRig.from_dict(fisheye.to_dict()).lens_model == "fisheye"
    assert fisheye.scaled_to((120, 160)).lens_model == "fisheye"
    older = {k: v for k, v in rig.to_dict().items() if k != "lens_model"}  # run.json written before lens models
    assert StereoRig.from_dict(older).lens_model == "pinhole"
    with pytest.raises(InputError, match="lens model 'omni' is not one of pinhole, fisheye"):
        StereoRig(K, np.zeros(4), K, np.zeros(4), np.eye(3), np.array([-0.1, 0.0, 0.0]), lens_model="omni")
    with pytest.raises(InputError, match="calibrated at 320x240, the frames are 320x200"):
        rectify_rig(rig, (200, 320))
    with pytest.raises(InputError, match="swapped"):
        rectify_rig(StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([0.1, 0.0, 0.0])), (240, 320))
    with pytest.raises(InputError, match="vertical"):
        rectify_rig(StereoRig(K, np.zeros(5), K, np.zeros(5), np.eye(3), np.array([0.0, -0.1, 0.0])), (240, 320))
    with pytest.raises(InputError, match="not a rotation"):
        StereoRig(K, np.zeros(5), K, np.zeros(5), 2 * np.eye(3), np.array([-0.1, 0.0, 0.0]))
    with pytest.raises(InputError, match="D2 of a pinhole lens must hold 4, 5, 8, 12 or 14 coefficients, got 3"):
        StereoRig(K, np.zeros(5), K, np.zeros(3), np.eye(3), np.array([-0.1, 0.0, 0.0]))


def test_a_rig_without_a_common_view_is_refused_and_one_partly_black_is_measured() -> None:
    """A camera turned 90 deg (a Kalibr ``T_cn_cnm1`` of another rig): OpenCV still gives a finite
    rectification, whose left view lies wholly outside the left image, so it is refused with the
    shares; turned 40 deg, a third of the left view is black, which is said; a rig rectified as it
    should be is covered wholly."""
    turned = StereoRig(K, np.zeros(5), K, np.zeros(5), np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
                       np.array([-0.2, 0.0, 0.0]))
    with pytest.raises(InputError) as err:
        rectify_rig(turned, (240, 320))
    assert str(err.value) == ("the stereo rig cannot be rectified (no common view): 0.0 % of the rectified left view "
                              "and 100.0 % of the right one lie inside the cameras' images; are R and T the right "
                              "camera's pose in the left camera's frame?")
    rect = rectify_rig(replace(turned, R=rot("y", -40.0)), (240, 320))
    assert rect.coverage() == pytest.approx((0.6813, 1.0), abs=1e-4)
    assert coverage_warnings(rect) == [
        "68.1 % of the rectified left view and 100.0 % of the right one lie inside the cameras' images; the rest of "
        "each view is black, where no disparity is found (cameras turned far from each other: are R and T the rig's?)"
    ]
    black = rect.remap(np.full((240, 320, 3), 200, np.uint8), "left")
    assert (black == 0).all(axis=2).mean() == pytest.approx(1 - rect.coverage()[0], abs=0.01)  # the share is the black
    rig, _ = _raw_rig()
    good = rectify_rig(rig, (240, 320))
    assert good.coverage() == (1.0, 1.0) and coverage_warnings(good) == []


def test_coverage_is_measured_once_per_rectification(monkeypatch):
    """rectify_rig measures the coverage (full-size masks of both remap tables) and the rectification
    keeps it: coverage_warnings and the other callers of a run do not measure it again."""
    rig, _ = _raw_rig()
    rect = rectify_rig(rig, (240, 320))
    first = rect.coverage()
    means = []
    real_mean = np.mean
    monkeypatch.setattr(np, "mean", lambda *a, **k: means.append(1) or real_mean(*a, **k))
    for mx, my in rect.maps:
        mx[:] = -10.0  # tables changed after the fact: the kept shares are returned, not measured anew
    assert rect.coverage() == first and rect.coverage() is rect.coverage()
    coverage_warnings(rect)
    assert means == []
    assert replace(rect).coverage() == (0.0, 0.0)  # a copy (replace) measures its own tables
    assert "_coverage" not in repr(rect)
