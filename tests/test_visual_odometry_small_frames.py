"""``--poses auto`` on frames too small for the direct alignment: the estimate fails (the frame
falls back) instead of taking a motion the alignment cannot fix."""

from __future__ import annotations

import numpy as np

from test_visual_odometry import CALIB, SCENE, _expected, render, rot
from tcstereo_cli.geometry.camera import disparity_from_depth
from tcstereo_cli.geometry.direct_alignment import align_direct
from tcstereo_cli.geometry.pose import make_pose
from tcstereo_cli.geometry.visual_odometry import OnlineTrajectory, VisualOdometry, VOConfig

#: PnP starved of features (at most 10 corners, 20 needed): every estimate goes to the direct alignment
STARVED = VOConfig(max_features=10, min_inliers=20)
MOTION = make_pose(rot("y", 1.0), np.array([0.02, 0.0, 0.05]))  # 1 deg of yaw, 5.4 cm


def _views(width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, object]:
    """The three-plane scene ``width`` px wide (4:3): previous left, exact disparity, current left,
    previous right, current right and the calibration, the camera moving by :data:`MOTION`."""
    s = width / 320
    cal = CALIB.scaled(s, s)
    size = (round(240 * s), width)

    def right(T: np.ndarray) -> np.ndarray:
        return render(SCENE, T @ make_pose(np.eye(3), [cal.baseline_m, 0.0, 0.0]), cal, size)[0]

    prev, depth = render(SCENE, np.eye(4), cal, size)
    cur, _ = render(SCENE, MOTION, cal, size)
    return prev, disparity_from_depth(depth, cal), cur, right(np.eye(4)), right(MOTION), cal


def test_frames_narrower_than_80_px_are_not_aligned_and_fall_back() -> None:
    """At 64x48, with exact depth, the direct alignment's motion was 11 mm off the 54 mm step (1 mm
    at 80x60); on the network's disparity of smaller frames, 1.7-5 times the step. The estimate
    fails, saying why, and the trajectory takes the frame as a fallback."""
    prev, disp, cur, prev_r, cur_r, cal = _views(64)
    est = VisualOdometry(STARVED).estimate(prev, disp, cur, cal, prev_right=prev_r, cur_right=cur_r)
    assert not est.ok and est.reason == ("too few feature matches (10 < 20): too little texture?; direct alignment: "
                                         "frames 64 px wide are too small to align (need 80 px)")
    np.testing.assert_array_equal(est.T_cur_prev, np.eye(4))
    traj = OnlineTrajectory()
    traj.update(None, 0)
    assert traj.update(est, 1) is None and traj.failures[0]["pose"] == "held"
    assert not align_direct(prev, disp, cur, cal, cur_r, prev_r).ok


def test_frames_80_px_wide_are_still_aligned() -> None:
    prev, disp, cur, prev_r, cur_r, cal = _views(80)
    est = VisualOdometry(STARVED).estimate(prev, disp, cur, cal, prev_right=prev_r, cur_right=cur_r)
    assert est.ok and est.method == "direct"
    assert np.linalg.norm(est.T_cur_prev[:3, 3] - _expected(MOTION)[:3, 3]) < 0.002
