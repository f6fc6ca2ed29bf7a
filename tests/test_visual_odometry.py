"""Tests of geometry/visual_odometry.py on rendered scenes with a known motion.

Each view is rendered independently by ray casting: every pixel's ray is
intersected with a few textured planes given in the world frame (the previous
camera's frame), the nearest hit gives the depth, and its plane coordinates
sample a fixed noise texture with ``cv2.remap`` (inverse mapping). The second
view therefore follows exactly from the known pose, and the first view's
disparity is exact.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from tcstereo_cli.geometry.camera import StereoCalibration, disparity_from_depth
from tcstereo_cli.geometry.pose import make_pose, relative_pose, rotation_angle_deg
from tcstereo_cli.geometry.visual_odometry import (
    OnlineTrajectory,
    PoseEstimate,
    VisualOdometry,
    VOConfig,
    lift_to_3d,
    refine_disparity_at_points,
    sample_disparity,
)

# 320x240: at 160x120 a 10 cm forward step moves the image by ~1.5 px, so 1 % of it is ~0.02 px
# of systematic tracking error, below what LK reaches on such a small image.
H, W = 240, 320
CALIB = StereoCalibration(fx=240.0, fy=240.0, cx=159.5, cy=119.5, baseline_m=0.1)
TEXELS_PER_M = 160.0


@dataclass(frozen=True)
class Plane:
    origin: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    v_axis: tuple[float, float, float]
    bounds: tuple[float, float, float, float] | None = None  # umin, umax, vmin, vmax (metres)
    tex_offset: tuple[float, float] = (1024.0, 1024.0)
    shade: float | None = None  # a constant grey level instead of the texture


def _texture(seed: int = 0) -> np.ndarray:
    """Band-limited noise, 2048 x 2048 texels, values in [0, 255] (float32)."""
    rng = np.random.default_rng(seed)
    fine = cv2.GaussianBlur(rng.uniform(0, 1, (2048, 2048)).astype(np.float32), (0, 0), 3.0)
    coarse = cv2.GaussianBlur(rng.uniform(0, 1, (2048, 2048)).astype(np.float32), (0, 0), 12.0)
    tex = fine / fine.std() + 0.5 * coarse / coarse.std()
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    return (tex * 255.0).astype(np.float32)


TEXTURE = _texture()


def _box(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> Plane:
    """A bounded fronto-parallel card, 1.0 x 0.9 m at 2.5 m in front of the wall (a depth edge)."""
    return Plane((-1.1 + dx, -0.5 + dy, 2.5 + dz), (1, 0, 0), (0, 1, 0), (0.0, 1.0, 0.0, 0.9), (400.0, 600.0))


WALL = Plane((0.0, 0.0, 4.0), (1, 0, 0), (0, 1, 0), None, (1024.0, 1024.0))
GROUND = Plane((0.0, 1.0, 0.0), (1, 0, 0), (0, 0, 1), None, (1024.0, 200.0))


def render(
    planes: list[Plane], T_world_cam: np.ndarray, calib: StereoCalibration = CALIB, size: tuple[int, int] = (H, W)
) -> tuple[np.ndarray, np.ndarray]:
    """Grey image ``[H, W]`` uint8 and depth ``[H, W]`` float64 (0 = no hit) of the planes."""
    h, w = size
    x, y = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays_c = np.stack([(x - calib.cx) / calib.fx, (y - calib.cy) / calib.fy, np.ones_like(x)], -1)
    R, C = T_world_cam[:3, :3], T_world_cam[:3, 3]
    rays_w = rays_c @ R.T
    best = np.full((h, w), np.inf)
    tex_u = np.zeros((h, w), np.float32)
    tex_v = np.zeros((h, w), np.float32)
    shade = np.full((h, w), np.nan, np.float32)
    for p in planes:
        o, a, b = (np.asarray(v, dtype=np.float64) for v in (p.origin, p.u_axis, p.v_axis))
        n = np.cross(a, b)
        denom = rays_w @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((o - C) @ n) / denom  # ray parameter = camera depth because rays_c has z = 1
        P = C + s[..., None] * rays_w
        u, v = (P - o) @ a, (P - o) @ b
        hit = np.isfinite(s) & (s > 1e-6)
        if p.bounds is not None:
            u0, u1, v0, v1 = p.bounds
            hit &= (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)
        closer = hit & (s < best)
        best[closer] = s[closer]
        tex_u[closer] = (u[closer] * TEXELS_PER_M + p.tex_offset[0]).astype(np.float32)
        tex_v[closer] = (v[closer] * TEXELS_PER_M + p.tex_offset[1]).astype(np.float32)
        shade[closer] = np.nan if p.shade is None else p.shade
    img = cv2.remap(TEXTURE, tex_u, tex_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    img = np.where(np.isnan(shade), img, shade)
    depth = np.where(np.isfinite(best), best, 0.0)
    img[depth == 0] = 0.0
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), depth


def rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


SCENE = [WALL, GROUND, _box()]


def _pair(T_world_cur: np.ndarray, scene_cur: list[Plane] | None = None):
    prev_img, prev_depth = render(SCENE, np.eye(4))
    cur_img, _ = render(SCENE if scene_cur is None else scene_cur, T_world_cur)
    return prev_img, disparity_from_depth(prev_depth, CALIB), cur_img


def _expected(T_world_cur: np.ndarray) -> np.ndarray:
    return relative_pose(np.eye(4), T_world_cur)  # T_cur_prev


def test_render_is_consistent_with_the_pose():
    """The renderer itself: a wall point seen at pixel p in view 1 lands where projection predicts in view 2."""
    T = make_pose(np.eye(3), np.array([0.2, 0.0, 0.0]))
    img0, d0 = render([WALL], np.eye(4))
    img1, _ = render([WALL], T)
    # A 0.2 m sideways move in front of a wall at 4 m shifts the image by fx * 0.2 / 4 = 12 px to the left.
    np.testing.assert_allclose(d0, 4.0)
    assert np.abs(img1[:, 10:300].astype(int) - img0[:, 22:312].astype(int)).max() <= 1
    assert np.abs(img1[:, 10:300].astype(int) - img0[:, 10:300].astype(int)).mean() > 5


def test_pure_translation_within_one_percent():
    t = np.array([0.05, -0.02, 0.1])
    T_world_cur = make_pose(np.eye(3), t)
    est = VisualOdometry().estimate(*_pair(T_world_cur), CALIB)
    assert est.ok, est.reason
    exp = _expected(T_world_cur)
    np.testing.assert_allclose(exp[:3, 3], -t)  # the convention: T_cur_prev moves points by -t
    assert np.linalg.norm(est.T_cur_prev[:3, 3] - exp[:3, 3]) < 0.01 * np.linalg.norm(t)
    assert rotation_angle_deg(est.T_cur_prev[:3, :3]) < 0.1
    assert est.n_inliers >= 100 and est.reprojection_rmse_px < 0.5


def test_pure_rotation_within_a_tenth_of_a_degree():
    R = rot("y", 3.0) @ rot("x", -1.5) @ rot("z", 1.0)
    T_world_cur = make_pose(R, np.zeros(3))
    est = VisualOdometry().estimate(*_pair(T_world_cur), CALIB)
    assert est.ok, est.reason
    exp = _expected(T_world_cur)
    err = rotation_angle_deg(est.T_cur_prev[:3, :3].T @ exp[:3, :3])
    assert err < 0.1
    assert rotation_angle_deg(est.T_cur_prev[:3, :3]) == pytest.approx(rotation_angle_deg(R), abs=0.1)
    assert np.linalg.norm(est.T_cur_prev[:3, 3]) < 0.005  # 5 mm: no translation to speak of


def test_static_camera_is_identity():
    est = VisualOdometry().estimate(*_pair(np.eye(4)), CALIB)
    assert est.ok and est.method == "static", est.reason
    np.testing.assert_array_equal(est.T_cur_prev, np.eye(4))
    # with a grey level of noise the frames differ: tracking and PnP give the identity all the same
    prev, disp, cur = _pair(np.eye(4))
    noisy = np.clip(cur.astype(np.int16) + np.random.default_rng(0).integers(-2, 3, cur.shape), 0, 255).astype(np.uint8)
    est = VisualOdometry().estimate(prev, disp, noisy, CALIB)
    assert est.ok and est.method == "pnp", est.reason
    assert np.abs(est.T_cur_prev - np.eye(4)).max() < 1e-3


def test_a_flat_frame_after_a_textured_one_is_a_failure_not_a_still_camera():
    """PnP finds no corner in the flat frame, and the direct alignment fails too. Held at the
    identity (no iterations), where the residual-ratio check is waived for small motions, a
    still camera must still explain the images."""
    from tcstereo_cli.geometry.direct_alignment import DirectConfig, align_direct

    prev, disp, _ = _pair(np.eye(4))
    grey = np.full_like(prev, 128)
    est = VisualOdometry().estimate(prev, disp, grey, CALIB, prev_right=prev, cur_right=grey)
    assert not est.ok and "direct alignment" in est.reason, est.reason
    gp, gg = prev.astype(np.float64), grey.astype(np.float64)  # the renders are grey [H, W]
    held = align_direct(gp, disp, gg, CALIB, config=DirectConfig(iterations=0))
    assert not held.ok and held.reason.startswith("direct alignment: no motion explains the images"), held.reason
    assert align_direct(gp, disp, gp, CALIB, config=DirectConfig(iterations=0)).ok  # the same frame: still, rightly


def test_orb_tracker_recovers_translation():
    t = np.array([0.0, 0.0, 0.15])
    T_world_cur = make_pose(np.eye(3), t)
    est = VisualOdometry(VOConfig(tracker="orb")).estimate(*_pair(T_world_cur), CALIB)
    assert est.ok, est.reason
    # ORB keypoints are not sub-pixel (0.6-4.8 % over six texture seeds, LK: 0.1-0.4 %): a looser bound.
    assert np.linalg.norm(est.T_cur_prev[:3, 3] + t) < 0.06 * np.linalg.norm(t)
    assert rotation_angle_deg(est.T_cur_prev[:3, :3]) < 0.3


def test_moving_object_is_an_outlier():
    """The card moves 0.25 m sideways while the camera moves forward: the camera motion is still exact."""
    t = np.array([0.0, 0.0, 0.1])
    T_world_cur = make_pose(np.eye(3), t)
    pair = _pair(T_world_cur, scene_cur=[WALL, GROUND, _box(dx=0.25)])
    est = VisualOdometry().estimate(*pair, CALIB)
    assert est.ok, est.reason
    assert np.linalg.norm(est.T_cur_prev[:3, 3] + t) < 0.01 * np.linalg.norm(t)
    # The card (about 1/6 of the image) gave tracks, and they were rejected.
    assert est.n_lifted - est.n_inliers > 50


def test_flat_grey_image_fails_with_reason():
    grey = np.full((H, W, 3), 128, np.uint8)
    est = VisualOdometry().estimate(grey, np.full((H, W), 5.0, np.float32), grey, CALIB)
    assert not est.ok
    assert "too few feature matches" in est.reason
    np.testing.assert_array_equal(est.T_cur_prev, np.eye(4))
    assert est.n_inliers == 0 and np.isnan(est.reprojection_rmse_px)


@pytest.mark.parametrize("with_right", [False, True], ids=["left-only", "stereo-refined"])
def test_no_valid_disparity_fails_with_reason(with_right):
    """No point to lift (as when the two views are the same image): a reason, and no numpy
    warning from averaging an empty selection on the way."""
    prev, _, cur = _pair(make_pose(np.eye(3), np.array([0.05, 0.0, 0.0])))  # moved: not the static shortcut
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est = VisualOdometry().estimate(prev, np.zeros((H, W), np.float32), cur, CALIB,
                                        prev_right=prev if with_right else None)
    assert not est.ok and "valid depth" in est.reason and est.n_lifted == 0


def test_implausible_translation_is_rejected():
    T_world_cur = make_pose(np.eye(3), np.array([0.0, 0.0, 0.1]))  # one baseline
    pair = _pair(T_world_cur)
    assert VisualOdometry(VOConfig(max_translation_baselines=1.5)).estimate(*pair, CALIB).ok
    est = VisualOdometry(VOConfig(max_translation_baselines=0.5)).estimate(*pair, CALIB)
    assert not est.ok
    assert est.reason.startswith("implausible jump: translation 0.10")
    np.testing.assert_array_equal(est.T_cur_prev, np.eye(4))


def test_implausible_rotation_is_rejected():
    pair = _pair(make_pose(rot("y", 3.0), np.zeros(3)))
    est = VisualOdometry(VOConfig(max_rotation_deg=2.0)).estimate(*pair, CALIB)
    assert not est.ok and est.reason.startswith("implausible jump: rotation 3.0 deg")


def test_unrelated_images_fail():
    """A cut to another scene: tracks do not agree on any motion."""
    prev, disp, _ = _pair(np.eye(4))
    other = np.ascontiguousarray(np.flipud(np.fliplr(prev)))
    est = VisualOdometry().estimate(prev, disp, other, CALIB)
    assert not est.ok and est.reason


def test_shape_mismatch_raises():
    img = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(ValueError, match=r"\[240, 321\]"):
        VisualOdometry().estimate(img, np.zeros((H, W + 1)), img, CALIB)
    with pytest.raises(ValueError, match=r"\[4, 240, 320\]"):
        VisualOdometry().estimate(np.zeros((4, H, W)), np.zeros((H, W)), img, CALIB)


def test_lift_to_3d_values_and_edges():
    cal = StereoCalibration(fx=100.0, fy=50.0, cx=2.0, cy=1.0, baseline_m=0.2)
    disp = np.full((5, 8), 10.0, np.float32)
    disp[:, 5:] = 4.0  # a depth edge between columns 4 and 5
    disp[4, 0] = 0.0  # one invalid pixel
    pts = np.array([[1.0, 2.0], [1.5, 2.0], [4.0, 2.0], [6.5, 2.0], [0.0, 3.0], [8.0, 2.0], [7.0, 4.0]])
    xyz, ok = lift_to_3d(pts, disp, cal)
    # z = fx * B / d = 100 * 0.2 / 10 = 2 m; X = (x - cx) / fx * z; Y = (y - cy) / fy * z.
    np.testing.assert_allclose(xyz[0], [(1 - 2) / 100 * 2, (2 - 1) / 50 * 2, 2.0])
    np.testing.assert_allclose(xyz[1], [(1.5 - 2) / 100 * 2, 0.04, 2.0])
    # z = 20 / 4 = 5 m away from the edge.
    np.testing.assert_allclose(xyz[3], [(6.5 - 2) / 100 * 5, (2 - 1) / 50 * 5, 5.0])
    # Next to the edge, next to an invalid pixel, outside the image: rejected. Right border pixel: kept.
    assert ok.tolist() == [True, True, False, True, False, False, True]
    np.testing.assert_array_equal(xyz[~ok], 0.0)


def test_lift_to_3d_bilinear_on_a_slanted_plane_is_exact():
    """1/z is affine in the pixel coordinates on a plane, so bilinear disparity is exact there."""
    _, depth = render([GROUND], np.eye(4))
    disp = disparity_from_depth(depth, CALIB)
    pts = np.array([[60.3, 200.6], [240.9, 220.2]])
    xyz, ok = lift_to_3d(pts, disp, CALIB)
    assert ok.all()
    np.testing.assert_allclose(xyz[:, 1], 1.0, rtol=1e-4)  # the ground plane is y = 1 m


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="tracker"):
        VOConfig(tracker="sift")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="min_inlier_ratio"):
        VOConfig(min_inlier_ratio=1.5)


def _ok(T: np.ndarray) -> PoseEstimate:
    return PoseEstimate(T, 100, 90, 80, 0.2, True, "")


def test_online_trajectory_chains_and_extrapolates_on_failure():
    traj = OnlineTrajectory()
    np.testing.assert_array_equal(traj.update(None), np.eye(4))
    # The camera moves 1 m forward: points move 1 m towards it, T_cur_prev translation (0, 0, -1).
    step = make_pose(np.eye(3), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(traj.update(_ok(step))[:3, 3], [0, 0, 1])
    # Then it turns 90 deg about y (camera x -> world -z) and moves 1 m along its own z.
    turn = make_pose(rot("y", 90.0), np.zeros(3))  # T_world_cur rotation relative to prev
    T_cur_prev = np.linalg.inv(turn @ make_pose(np.eye(3), np.array([0.0, 0.0, 1.0])))
    p2 = traj.update(_ok(T_cur_prev))
    np.testing.assert_allclose(p2[:3, 3], [1.0, 0.0, 1.0], atol=1e-12)  # own z = world +x after the turn
    np.testing.assert_allclose(p2[:3, :3], rot("y", 90.0), atol=1e-12)
    # A failure returns None and records why; the written pose repeats the last motion:
    # another 90 deg turn about y (180 deg in all, own z = world -z), then 1 m along own z:
    # from (1, 0, 1) to (1, 0, 0).
    bad = PoseEstimate(np.eye(4), 3, 0, 0, float("nan"), False, "too few feature matches")
    assert traj.update(bad) is None
    np.testing.assert_allclose(traj.poses[-1][:3, 3], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(traj.poses[-1][:3, :3], rot("y", 180.0), atol=1e-12)
    assert traj.failures == [
        {"frame": 3, "ok": False, "reason": "too few feature matches", "n_matches": 3, "n_lifted": 0,
         "n_inliers": 0, "reprojection_rmse_px": None, "pose": "constant velocity"}
    ]
    # The next good estimate chains onto the extrapolated pose: 1 m along own z = world -z.
    p4 = traj.update(_ok(step))
    np.testing.assert_allclose(p4[:3, 3], [1.0, 0.0, -1.0], atol=1e-12)
    assert traj.frame_indices == [0, 1, 2, 3, 4]
    assert traj.as_array().shape == (5, 4, 4)
    traj.reset()
    assert traj.as_array().shape == (0, 4, 4) and traj.failures == []
    np.testing.assert_array_equal(traj.update(None, frame_index=7), np.eye(4))
    assert traj.frame_indices == [7]


def test_online_trajectory_holds_without_a_motion_and_after_too_many_failures():
    bad = PoseEstimate(np.eye(4), 3, 0, 0, float("nan"), False, "too few feature matches")
    traj = OnlineTrajectory(max_extrapolated=2)
    traj.update(None)
    # No motion accepted yet: nothing to extrapolate, the identity is held.
    assert traj.update(bad) is None
    np.testing.assert_array_equal(traj.poses[-1], np.eye(4))
    # 0.5 m forward per frame, then four failures: two extrapolated, then held.
    traj.update(_ok(make_pose(np.eye(3), np.array([0.0, 0.0, -0.5]))))
    for _ in range(4):
        assert traj.update(bad) is None
    np.testing.assert_allclose([p[2, 3] for p in traj.poses], [0.0, 0.0, 0.5, 1.0, 1.5, 1.5, 1.5], atol=1e-12)
    assert [f["pose"] for f in traj.failures] == ["held", "constant velocity", "constant velocity", "held", "held"]
    # A static camera stays exact through a failure: the last motion is the identity.
    static = OnlineTrajectory()
    static.update(None)
    static.update(_ok(np.eye(4)))
    static.update(bad)
    np.testing.assert_array_equal(static.poses[-1], np.eye(4))


def test_online_trajectory_rejects_misuse():
    traj = OnlineTrajectory()
    with pytest.raises(ValueError, match="first frame"):
        traj.update(_ok(np.eye(4)))
    traj.update(None)
    with pytest.raises(ValueError, match="only valid for the first frame"):
        traj.update(None)


def test_two_step_sequence_matches_ground_truth():
    """VO + OnlineTrajectory over three rendered frames recover the camera-to-world poses."""
    gt = [np.eye(4), make_pose(rot("y", 1.0), [0.03, 0.0, 0.08]), make_pose(rot("y", 2.0), [0.06, 0.0, 0.16])]
    frames = [render(SCENE, T) for T in gt]
    vo, traj = VisualOdometry(), OnlineTrajectory()
    traj.update(None)
    for k in (1, 2):
        est = vo.estimate(frames[k - 1][0], disparity_from_depth(frames[k - 1][1], CALIB), frames[k][0], CALIB)
        pose = traj.update(est)
        assert pose is not None, est.reason
        assert np.linalg.norm(pose[:3, 3] - gt[k][:3, 3]) < 0.01 * np.linalg.norm(gt[k][:3, 3])
        assert rotation_angle_deg(pose[:3, :3].T @ gt[k][:3, :3]) < 0.1


def _right_of(T_world_cam: np.ndarray) -> np.ndarray:
    """The right view of a rectified rig whose left camera is at ``T_world_cam``."""
    return render(SCENE, T_world_cam @ make_pose(np.eye(3), [CALIB.baseline_m, 0.0, 0.0]))[0]


def test_right_view_is_the_rectified_partner():
    """Independent check of the right view: a wall pixel at disparity d shows up d columns to the left."""
    left, depth = render([WALL], np.eye(4))
    right = render([WALL], make_pose(np.eye(3), [CALIB.baseline_m, 0.0, 0.0]))[0]
    d = CALIB.fx * CALIB.baseline_m / 4.0  # 6 px
    assert d == 6.0 and np.allclose(depth, 4.0)
    assert np.abs(right[:, 10:300].astype(int) - left[:, 16:306].astype(int)).max() <= 1


def test_refine_disparity_at_points_recovers_exact_disparity():
    left, depth = render(SCENE, np.eye(4))
    right = _right_of(np.eye(4))
    exact = disparity_from_depth(depth, CALIB)
    pts = cv2.goodFeaturesToTrack(left, 300, 0.01, 7).reshape(-1, 2).astype(np.float64)
    true_d, valid = sample_disparity(pts, exact)
    pts, true_d = pts[valid], true_d[valid]
    guess = 0.93 * true_d + 0.4  # a biased prediction, as an under-trained network gives
    d, ok = refine_disparity_at_points(left, right, pts, guess)
    assert ok.mean() > 0.8
    err = np.abs(d[ok] - true_d[ok])
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.1  # measured 0.0002 / 0.06 px
    assert (err > 0.5).mean() < 0.02  # a corner whose window straddles the card's edge
    np.testing.assert_array_equal(d[~ok], guess[~ok])
    # A guess far off (beyond max(3 px, 25 %)) is not accepted even when LK lands somewhere.
    _, ok_far = refine_disparity_at_points(left, right, pts, true_d + 12.0)
    assert ok_far.mean() < 0.2


def test_stereo_refinement_removes_the_scale_bias_of_a_biased_disparity():
    """With a disparity 6 % too small the translation comes out ~6 % too long; the right image fixes it."""
    t = np.array([0.03, 0.0, 0.12])
    T_world_cur = make_pose(np.eye(3), t)
    prev, disp, cur = _pair(T_world_cur)
    biased = 0.94 * disp
    exp = _expected(T_world_cur)[:3, 3]
    plain = VisualOdometry().estimate(prev, biased, cur, CALIB)
    refined = VisualOdometry().estimate(prev, biased, cur, CALIB, prev_right=_right_of(np.eye(4)))
    off = VisualOdometry(VOConfig(stereo_refine=False)).estimate(prev, biased, cur, CALIB, prev_right=_right_of(np.eye(4)))
    assert plain.ok and refined.ok and off.ok
    err_plain = np.linalg.norm(plain.T_cur_prev[:3, 3] - exp) / np.linalg.norm(t)
    err_refined = np.linalg.norm(refined.T_cur_prev[:3, 3] - exp) / np.linalg.norm(t)
    assert err_plain > 0.04
    assert err_refined < 0.01
    np.testing.assert_allclose(off.T_cur_prev, plain.T_cur_prev)


def test_right_view_without_matches_keeps_the_predicted_disparity():
    """A right image that matches nowhere (flat grey) must not cost points: the estimate is the one
    without a right image."""
    t = np.array([0.03, 0.0, 0.12])
    prev, disp, cur = _pair(make_pose(np.eye(3), t))
    plain = VisualOdometry().estimate(prev, disp, cur, CALIB)
    blank = VisualOdometry().estimate(prev, disp, cur, CALIB, prev_right=np.full((H, W, 3), 128, np.uint8))
    assert plain.ok and blank.ok
    assert blank.n_lifted == plain.n_lifted
    np.testing.assert_allclose(blank.T_cur_prev, plain.T_cur_prev)


def test_pose_explaining_only_a_minority_of_tracks_is_rejected():
    """Depth scrambled (a factor far from 1 per 20x20 block) on the left 90 % of the image: the
    best RANSAC pose explains a minority of the tracks and is wrong. The default inlier ratio
    (0.4) rejects it; a permissive one accepts it."""
    t = np.array([0.2, 0.0, 0.1])
    prev, disp, cur = _pair(make_pose(np.eye(3), t))
    factors = np.random.default_rng(1).choice([0.25, 0.4, 2.5, 4.0], size=(H // 20 + 1, W // 20 + 1))
    scramble = np.kron(factors, np.ones((20, 20)))[:H, :W]
    wrong = disp.copy()
    wrong[:, : int(0.9 * W)] *= scramble[:, : int(0.9 * W)]
    loose = VisualOdometry(VOConfig(min_inlier_ratio=0.1)).estimate(prev, wrong, cur, CALIB)
    strict = VisualOdometry().estimate(prev, wrong, cur, CALIB)
    assert loose.ok, loose.reason
    assert loose.n_inliers < 0.4 * loose.n_lifted  # measured 0.30
    assert np.linalg.norm(loose.T_cur_prev[:3, 3] + t) > 0.1  # and it is wrong: 0.22 m off
    assert not strict.ok and strict.reason.startswith("too few PnP inliers")
