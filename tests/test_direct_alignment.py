"""Tests of geometry/direct_alignment.py and of the direct fallback of VisualOdometry.

Scenes are the ray-cast three-plane scenes of ``tests/test_visual_odometry.py``
(wall, ground, card; exact depth, views rendered independently from the known
poses), so the true motion and the previous disparity are exact.
"""

from __future__ import annotations

import numpy as np
import pytest

from test_visual_odometry import CALIB, H, W, _expected, _pair, _right_of, rot
from tcstereo_cli.geometry.direct_alignment import DirectConfig, align_direct, stereo_photometry
from tcstereo_cli.geometry.pose import make_pose, rotation_angle_deg
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, VisualOdometry, VOConfig

MOTIONS = {
    "turn and step": make_pose(rot("y", 3.0), np.array([0.05, 0.0, 0.1])),
    "forward": make_pose(np.eye(3), np.array([0.0, 0.0, 0.1])),
    "pitch": make_pose(rot("x", 2.0), np.zeros(3)),
}


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error in metres, rotation error in degrees) of ``T_est`` against ``T_true``."""
    E = np.linalg.inv(T_true) @ T_est
    return float(np.linalg.norm(E[:3, 3])), rotation_angle_deg(E[:3, :3])


@pytest.mark.parametrize("with_right", [False, True], ids=["left only", "left and right"])
@pytest.mark.parametrize("name", list(MOTIONS))
def test_known_motion_is_recovered_from_the_identity(name, with_right):
    """A 3 deg turn moves the image by 12.6 px at fx = 240: the pyramid must bring it in."""
    T_world_cur = MOTIONS[name]
    prev, disp, cur = _pair(T_world_cur)
    right = _right_of(T_world_cur) if with_right else None
    res = align_direct(prev, disp, cur, CALIB, right)
    assert res.ok, res.reason
    dt, dr = _errors(res.T_cur_prev, _expected(T_world_cur))
    # bound: 1 mm (1 % of the 10 cm steps) and 0.02 deg; measured 0.10-0.18 mm and <= 0.003 deg
    assert dt < 1e-3 and dr < 0.02, (dt, dr)
    assert res.residual < 0.5 * res.residual_static
    assert res.n_points >= (2 if with_right else 1) * 1000


def test_static_camera_gives_the_identity():
    prev, disp, _ = _pair(np.eye(4))
    res = align_direct(prev, disp, prev, CALIB)
    assert res.ok, res.reason
    np.testing.assert_allclose(res.T_cur_prev, np.eye(4), atol=1e-5)
    assert res.motion_px < 0.01


def test_flat_image_fails_with_reason():
    grey = np.full((H, W), 128, np.uint8)
    res = align_direct(grey, np.full((H, W), 5.0, np.float32), grey, CALIB)
    assert not res.ok and "too few high-gradient pixels" in res.reason
    np.testing.assert_array_equal(res.T_cur_prev, np.eye(4))


def test_cut_to_another_scene_fails():
    prev, disp, _ = _pair(np.eye(4))
    other = np.ascontiguousarray(np.flipud(np.fliplr(prev)))
    res = align_direct(prev, disp, other, CALIB)
    assert not res.ok and "explains too little" in res.reason
    np.testing.assert_array_equal(res.T_cur_prev, np.eye(4))


def test_independent_noise_fails():
    """Two frames of sensor noise only: any motion explains them as badly as none."""
    rng = np.random.default_rng(0)
    a, b = (np.clip(128 + rng.normal(0, 6, (H, W)), 0, 255).astype(np.uint8) for _ in range(2))
    res = align_direct(a, np.full((H, W), 6.0, np.float32), b, CALIB)
    assert not res.ok and "explains too little" in res.reason


def test_a_frame_of_noise_after_a_textured_one_fails():
    """A textured frame, then uniform noise in both views: on an audit's generated frames the
    robust fit found a motion of 0.4 m that more than halved the residual of the unrelated images
    (34.7 against 81.8 grey levels), which the residual ratio let through; here the ratio is
    switched off to stand for that, and the two images do not correlate."""
    prev, disp, _ = _pair(np.eye(4))
    rng = np.random.default_rng(1)
    left, right = (rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(2))
    res = align_direct(prev, disp, left, CALIB, right, _right_of(np.eye(4)),
                       config=DirectConfig(max_residual_ratio=1.0))
    assert not res.ok and "do not correlate under its motion" in res.reason, res
    assert abs(res.correlation) < 0.1
    np.testing.assert_array_equal(res.T_cur_prev, np.eye(4))
    # the same frames, correlated: a real motion keeps its correlation high
    T_world_cur = MOTIONS["turn and step"]
    prev, disp, cur = _pair(T_world_cur)
    ok = align_direct(prev, disp, cur, CALIB, _right_of(T_world_cur))
    assert ok.ok and ok.correlation > 0.9, ok


def test_too_few_points_in_view_fails():
    prev, disp, cur = _pair(MOTIONS["turn and step"])
    res = align_direct(prev, disp, cur, CALIB, config=DirectConfig(min_points=10**6))
    assert not res.ok and "stay in view" in res.reason


def test_stereo_photometry_recovers_the_right_cameras_response():
    left, disp, _ = _pair(np.eye(4))
    right = _right_of(np.eye(4)).astype(np.float32)
    gain, bias = stereo_photometry(left, 0.8 * right + 12.0, disp)
    assert gain == pytest.approx(0.8, abs=0.01) and bias == pytest.approx(12.0, abs=1.0)
    gain, bias = stereo_photometry(left, right, disp)
    assert gain == pytest.approx(1.0, abs=0.01) and bias == pytest.approx(0.0, abs=1.0)
    # no usable disparity: the cameras are taken to respond alike
    assert stereo_photometry(left, right, np.zeros((H, W), np.float32)) == (1.0, 0.0)


def test_right_camera_with_another_response_is_corrected():
    """A right camera 30 % darker: measured on the previous pair and undone, the estimate keeps its accuracy."""
    T_world_cur = MOTIONS["turn and step"]
    prev, disp, cur = _pair(T_world_cur)
    dark = lambda img: np.clip(0.7 * img.astype(np.float32) + 5.0, 0, 255)  # noqa: E731
    res = align_direct(prev, disp, cur, CALIB, dark(_right_of(T_world_cur)), dark(_right_of(np.eye(4))))
    assert res.ok, res.reason
    dt, dr = _errors(res.T_cur_prev, _expected(T_world_cur))
    assert dt < 1e-3 and dr < 0.02, (dt, dr)


def test_shape_mismatch_raises():
    img = np.zeros((H, W), np.uint8)
    with pytest.raises(ValueError, match=r"\[240, 321\]"):
        align_direct(img, np.zeros((H, W + 1)), img, CALIB)
    with pytest.raises(ValueError, match="cur_right_gray"):
        align_direct(img, np.zeros((H, W)), img, CALIB, np.zeros((H + 1, W)))


# -- the fallback inside VisualOdometry ---------------------------------------------------------

#: PnP starved of features (at most 10 corners, 20 needed), so every estimate goes to the fallback
STARVED = VOConfig(max_features=10, min_inliers=20)


def test_visual_odometry_falls_back_to_direct_alignment_when_pnp_fails():
    T_world_cur = MOTIONS["turn and step"]
    prev, disp, cur = _pair(T_world_cur)
    est = VisualOdometry(STARVED).estimate(prev, disp, cur, CALIB, prev_right=_right_of(np.eye(4)),
                                           cur_right=_right_of(T_world_cur))
    assert est.ok and est.reason == ""
    assert est.method == "direct" and est.pnp_reason.startswith("too few feature matches")
    dt, dr = _errors(est.T_cur_prev, _expected(T_world_cur))
    assert dt < 1e-3 and dr < 0.02, (dt, dr)
    assert est.to_dict()["method"] == "direct" and est.to_dict()["pnp_reason"] == est.pnp_reason
    # PnP's own estimate says nothing of a method
    assert "method" not in VisualOdometry().estimate(prev, disp, cur, CALIB).to_dict()


def test_direct_fallback_can_be_switched_off():
    prev, disp, cur = _pair(MOTIONS["turn and step"])
    est = VisualOdometry(VOConfig(max_features=10, min_inliers=20, direct_fallback=False)).estimate(
        prev, disp, cur, CALIB
    )
    assert not est.ok and est.method == "pnp" and est.reason.startswith("too few feature matches")
    assert "direct alignment" not in est.reason


def test_failed_fallback_reports_both_reasons():
    grey = np.full((H, W, 3), 128, np.uint8)
    est = VisualOdometry().estimate(grey, np.full((H, W), 5.0, np.float32), grey, CALIB)
    assert not est.ok
    assert "too few feature matches" in est.reason and "too few high-gradient pixels" in est.reason


def test_implausible_direct_motion_is_rejected():
    pair = _pair(make_pose(rot("y", 3.0), np.zeros(3)))
    est = VisualOdometry(VOConfig(max_features=10, min_inliers=20, max_rotation_deg=2.0)).estimate(*pair, CALIB)
    assert not est.ok and "implausible jump: rotation 3.0 deg" in est.reason
    np.testing.assert_array_equal(est.T_cur_prev, np.eye(4))


def test_online_trajectory_records_direct_frames():
    T_world_cur = MOTIONS["forward"]
    prev, disp, cur = _pair(T_world_cur)
    est = VisualOdometry(STARVED).estimate(prev, disp, cur, CALIB)
    traj = OnlineTrajectory()
    traj.update(None, 0)
    pose = traj.update(est, 1)
    assert pose is not None and traj.failures == []
    assert traj.direct_frames == [{"frame": 1, "pnp_reason": est.pnp_reason}]
    np.testing.assert_allclose(pose[:3, 3], T_world_cur[:3, 3], atol=1e-3)
    traj.reset()
    assert traj.direct_frames == []
