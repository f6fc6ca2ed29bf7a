"""Online camera motion from the stereo stream: frame-to-frame PnP on tracked features.

What ``--poses auto`` uses when no pose file is given. For each new frame the
previous left image, the previous frame's predicted disparity and the current
left image give the rigid motion ``T_cur_prev`` (maps points in the previous
camera frame to the current camera frame, see ``geometry/pose.py``):

1. **Track** corners from the previous to the current left image: Shi-Tomasi
   corners tracked by pyramidal Lucas-Kanade, kept only when the backward track
   returns within ``fb_max_px`` of the start (forward-backward check). ORB
   with a ratio test and a mutual check is the alternative (``tracker="orb"``);
   LK is the default because on the generated sequences it is both more accurate
   (sub-pixel matches, no descriptor quantisation) and faster (see
   ``docs/poses_auto.md``).
2. **Lift** the previous points to 3-D with the previous disparity (bilinear),
   keeping a point only where the whole 3x3 neighbourhood is valid
   (``> min_disparity_px``) and smooth (spread ``<= max(discontinuity_abs_px,
   discontinuity_rel * d)``), so points on depth edges, where the interpolated
   depth is a blend of fore- and background, are dropped. When the previous
   **right** image is given, each point's disparity is then re-measured where it
   matters, at the corner itself: Lucas-Kanade from the left to the right image,
   started at the predicted match ``x - d``, checked forward-backward, on the same
   row (``|dy| <= stereo_max_dy_px``) and near the prediction
   (:func:`refine_disparity_at_points`). A predicted disparity a few per cent off
   scales the whole translation by as much; the corner match is sub-pixel.
3. **Solve** ``cv2.solvePnPRansac`` (AP3P minimal solver, reprojection threshold
   ``ransac_reproj_px``, confidence ``ransac_confidence``), then refine on the
   inliers with ``cv2.solvePnPRefineLM``, then three times re-select the inliers with the
   refined pose at a shrinking threshold and refine again. Independently moving objects and
   bad tracks are RANSAC outliers.
4. **Check**: too few inliers (absolute or as a fraction of the lifted matches),
   inliers bunched in a small part of the image (ill-conditioned), a non-finite
   solution, points behind the camera, a large residual, or an implausible jump
   (rotation above ``max_rotation_deg`` or translation above
   ``max_translation_baselines`` stereo baselines per frame) give
   ``ok=False`` with a one-line ``reason``; ``T_cur_prev`` is then the identity.
5. **Fall back to direct alignment** (``direct_fallback``): when PnP fails, the
   photometric alignment of ``geometry/direct_alignment.py`` (high-gradient pixels
   of the previous image, both current views) gets a chance, with its own
   self-check and the same plausibility limits. On frames facing an almost
   texture-less wall, where corners are too few for PnP, the remaining edges fix
   the motion, if less precisely (``docs/poses_auto.md``). Its estimates carry
   ``method="direct"``.

:class:`VisualOdometry` holds only its configuration: ``estimate`` is a pure
function of its arguments, so one instance can serve several streams.
:class:`OnlineTrajectory` is the small stateful part that chains the relative
motions into camera-to-world poses ``T_world_cam``; :meth:`OnlineTrajectory.to_dict` and
:meth:`OnlineTrajectory.from_dict` save and restore it exactly (a run's resume point), as it stands
or as it stood at a :class:`TrajectoryMark`.

Conventions: pixels and camera frame as in ``geometry/camera.py`` (``x`` right,
``y`` down, ``z`` forward, pixel centres at integers, metres); disparity in
pixels of the left image, ``0`` = invalid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration, depth_from_disparity
from tcstereo_cli.geometry.direct_alignment import DirectConfig, align_direct
from tcstereo_cli.geometry.pose import invert_pose, make_pose, rotation_angle_deg
from tcstereo_cli.io.poses import Trajectory, write_pose_files
from tcstereo_cli.resume_point import saved_array

__all__ = [
    "OnlineTrajectory",
    "PoseEstimate",
    "TrajectoryMark",
    "VOConfig",
    "VisualOdometry",
    "backproject",
    "lift_to_3d",
    "refine_disparity_at_points",
    "sample_disparity",
]


@dataclass(frozen=True)
class VOConfig:
    """Options of :class:`VisualOdometry`; defaults suit 320-1280 px wide images.

    Attributes:
        tracker: ``"lk"`` (Shi-Tomasi + pyramidal Lucas-Kanade, forward-backward
            checked) or ``"orb"`` (ORB descriptors, Hamming ratio test + mutual check).
        max_features: corners / keypoints detected in the previous image.
        min_corner_distance_px: minimum distance between detected corners (LK).
        corner_quality: Shi-Tomasi quality level relative to the best corner (LK).
        lk_window_px: LK window side, pixels; ``0`` = automatic, about 1/40 of the
            image width (odd, 9..31: 17 at 640 px). A window much larger than that
            loses accuracy under forward motion (the patch changes scale inside it)
            and near depth edges. lk_levels: pyramid levels above the base.
        fb_max_px: largest forward-backward round-trip error of a kept LK track, pixels.
        orb_ratio: Lowe ratio of the best to the second-best Hamming distance (ORB).
        min_disparity_px: disparities at or below this are invalid for lifting.
        discontinuity_abs_px, discontinuity_rel: a point is dropped when the
            disparity spread (max - min) in its 3x3 neighbourhood exceeds
            ``max(discontinuity_abs_px, discontinuity_rel * d)``.
        ransac_reproj_px: RANSAC / final inlier threshold, pixels.
        ransac_confidence: RANSAC confidence; ransac_iterations: iteration cap.
        refine_residual_factor: the refinement keeps matches whose residual is at
            most this times the median inlier residual (capped at ``ransac_reproj_px``).
        min_inliers: fewest inliers accepted; min_inlier_ratio: fewest inliers
            as a fraction of the lifted matches. A true motion explains most tracks
            (0.46-1.0 measured on generated sequences, the lowest with large moving
            objects); a pose fitted to noise explains few (0.17-0.32 on a texture-less
            wall, 0.2 m off).
        min_spread: inliers' standard deviation in x and in y, as a fraction of
            the image width / height, below which the solution is called degenerate.
        max_rmse_px: largest accepted inlier reprojection RMSE, pixels.
        max_rotation_deg: largest plausible rotation per frame, degrees.
        max_translation_baselines: largest plausible translation per frame, in
            stereo baselines.
        static_max_diff: when the two left images differ by at most this (mean absolute,
            grey levels) the camera stood still: the identity, ``method="static"``, whatever
            tracking would say (a frame repeated by the recorder, a tripod).
        stereo_refine: re-measure the lifted points' disparity by left-right matching
            when the previous right image is given.
        stereo_max_dy_px: largest vertical offset of a left-right match (rectified rig).
        stereo_max_change_abs_px, stereo_max_change_rel: a re-measured disparity is kept
            when it is within ``max(abs, rel * d)`` of the predicted ``d``.
        direct_fallback: when tracking and PnP fail, try the photometric alignment of
            ``geometry/direct_alignment.py`` before giving up on the frame.
        direct: its options.
    """

    tracker: Literal["lk", "orb"] = "lk"
    max_features: int = 1000
    min_corner_distance_px: float = 7.0
    corner_quality: float = 0.005
    lk_window_px: int = 0
    lk_levels: int = 3
    fb_max_px: float = 0.5
    orb_ratio: float = 0.8
    min_disparity_px: float = 1.0
    discontinuity_abs_px: float = 1.0
    discontinuity_rel: float = 0.1
    ransac_reproj_px: float = 1.5
    ransac_confidence: float = 0.999
    ransac_iterations: int = 500
    refine_residual_factor: float = 2.5
    min_inliers: int = 20
    min_inlier_ratio: float = 0.4
    min_spread: float = 0.05
    max_rmse_px: float = 1.5
    max_rotation_deg: float = 15.0
    max_translation_baselines: float = 5.0
    static_max_diff: float = 0.5
    stereo_refine: bool = True
    stereo_max_dy_px: float = 0.5
    stereo_max_change_abs_px: float = 3.0
    stereo_max_change_rel: float = 0.25
    direct_fallback: bool = True
    direct: DirectConfig = field(default_factory=DirectConfig)

    def __post_init__(self) -> None:
        if self.tracker not in ("lk", "orb"):
            raise ValueError(f"VOConfig.tracker must be 'lk' or 'orb', got {self.tracker!r}")
        if self.lk_window_px < 0 or (self.lk_window_px and self.lk_window_px < 3):
            raise ValueError(f"VOConfig.lk_window_px must be 0 (automatic) or >= 3, got {self.lk_window_px}")
        if self.max_features < 4 or self.min_inliers < 4:
            raise ValueError(
                f"VOConfig: max_features and min_inliers must be >= 4, got {self.max_features} and {self.min_inliers}"
            )
        if not 0.0 <= self.min_inlier_ratio <= 1.0:
            raise ValueError(f"VOConfig.min_inlier_ratio must be in [0, 1], got {self.min_inlier_ratio}")
        if self.ransac_reproj_px <= 0 or self.max_rotation_deg <= 0 or self.max_translation_baselines <= 0:
            raise ValueError(
                "VOConfig: ransac_reproj_px, max_rotation_deg and max_translation_baselines must be positive, got "
                f"{self.ransac_reproj_px}, {self.max_rotation_deg}, {self.max_translation_baselines}"
            )


@dataclass(frozen=True)
class PoseEstimate:
    """Result of one frame-to-frame motion estimate.

    Attributes:
        T_cur_prev: ``[4, 4]`` float64 rigid transform mapping points in the
            previous camera frame to the current camera frame (metres); the
            identity when ``ok`` is False.
        n_matches: feature matches between the two images.
        n_lifted: matches whose previous point has a valid, smooth disparity.
        n_inliers: final PnP inliers.
        reprojection_rmse_px: RMSE of the inliers' reprojection error, pixels
            (NaN when no pose was solved).
        ok: whether the estimate passed every check.
        reason: ``""`` when ``ok``; otherwise one line saying which check failed.
        method: ``"pnp"`` (features and PnP), ``"direct"`` (PnP failed and the
            photometric alignment gave the motion) or ``"static"`` (the images are the same).
        pnp_reason: with ``method="direct"``, why PnP failed.
    """

    T_cur_prev: np.ndarray
    n_matches: int
    n_lifted: int
    n_inliers: int
    reprojection_rmse_px: float
    ok: bool
    reason: str = ""
    method: Literal["pnp", "direct", "static"] = "pnp"
    pnp_reason: str = ""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (without the matrix), e.g. for ``run.json``."""
        out: dict[str, object] = {
            "ok": self.ok,
            "reason": self.reason,
            "n_matches": self.n_matches,
            "n_lifted": self.n_lifted,
            "n_inliers": self.n_inliers,
            "reprojection_rmse_px": None if not np.isfinite(self.reprojection_rmse_px) else self.reprojection_rmse_px,
        }
        if self.method == "direct":
            out.update(method=self.method, pnp_reason=self.pnp_reason)
        return out


def _to_gray(image: np.ndarray, name: str) -> np.ndarray:
    """``[H, W]`` uint8 grey from ``[H, W]`` or ``[H, W, 3]`` RGB uint8 (or float in [0, 255])."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 3:
        a = cv2.cvtColor(np.clip(a, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)
    elif a.ndim != 2:
        raise ValueError(f"{name}: expected an image [H, W] or [H, W, 3], got {list(a.shape)}")
    return np.clip(a, 0, 255).astype(np.uint8) if a.dtype != np.uint8 else a


def sample_disparity(
    points_xy: np.ndarray,
    disparity: np.ndarray,
    min_disparity_px: float = 1.0,
    discontinuity_abs_px: float = 1.0,
    discontinuity_rel: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Disparity of a map at left-image points, and whether it is usable there.

    The disparity is sampled bilinearly at each point. A point is valid when it
    lies inside the image, every disparity of the 3x3 neighbourhood of its
    nearest pixel is ``> min_disparity_px`` and finite, and the neighbourhood's
    spread (max - min) is ``<= max(discontinuity_abs_px, discontinuity_rel * d)``
    (no depth edge nearby).

    Args:
        points_xy: ``[N, 2]`` pixel coordinates ``(x, y)`` in the left image.
        disparity: ``[H, W]`` disparity, pixels (0 = invalid).
    Returns:
        ``(d [N] float64 pixels, valid [N] bool)``; ``d`` is 0 where not valid.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"sample_disparity: expected points [N, 2], got {list(pts.shape)}")
    disp = np.asarray(disparity, dtype=np.float32)
    if disp.ndim != 2:
        raise ValueError(f"sample_disparity: expected disparity [H, W], got {list(disp.shape)}")
    h, w = disp.shape
    disp = np.where(np.isfinite(disp), disp, 0.0).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    # Borders replicate, so a pixel on the image edge is judged on its in-image neighbours.
    d_min = cv2.erode(disp, kernel, borderType=cv2.BORDER_REPLICATE)
    d_max = cv2.dilate(disp, kernel, borderType=cv2.BORDER_REPLICATE)

    x, y = pts[:, 0], pts[:, 1]
    inside = np.isfinite(x) & np.isfinite(y) & (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    xi = np.clip(np.rint(np.where(inside, x, 0)), 0, w - 1).astype(np.int64)
    yi = np.clip(np.rint(np.where(inside, y, 0)), 0, h - 1).astype(np.int64)
    d = cv2.remap(
        disp,
        np.where(inside, x, 0).astype(np.float32).reshape(1, -1),
        np.where(inside, y, 0).astype(np.float32).reshape(1, -1),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(-1).astype(np.float64)
    lo, hi = d_min[yi, xi].astype(np.float64), d_max[yi, xi].astype(np.float64)
    smooth = (hi - lo) <= np.maximum(discontinuity_abs_px, discontinuity_rel * d)
    valid = inside & (lo > min_disparity_px) & smooth
    return np.where(valid, d, 0.0), valid


def backproject(points_xy: np.ndarray, d: np.ndarray, calib: StereoCalibration) -> np.ndarray:
    """``[N, 3]`` camera-frame points (metres) of left-image pixels ``[N, 2]`` with disparities
    ``[N]`` (pixels, > 0): ``z = fx B / d``, ``X = (x - cx) / fx z``, ``Y = (y - cy) / fy z``."""
    pts = np.asarray(points_xy, dtype=np.float64)
    z = depth_from_disparity(np.asarray(d, dtype=np.float64), calib).astype(np.float64)
    return np.stack([(pts[:, 0] - calib.cx) / calib.fx * z, (pts[:, 1] - calib.cy) / calib.fy * z, z], axis=-1)


def lift_to_3d(
    points_xy: np.ndarray,
    disparity: np.ndarray,
    calib: StereoCalibration,
    min_disparity_px: float = 1.0,
    discontinuity_abs_px: float = 1.0,
    discontinuity_rel: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """3-D camera-frame points of left-image pixels from a disparity map:
    :func:`sample_disparity` then :func:`backproject`.

    Args:
        points_xy: ``[N, 2]`` pixel coordinates ``(x, y)`` in the left image.
        disparity: ``[H, W]`` disparity, pixels (0 = invalid).
        calib: the rig's calibration (intrinsics of this image, baseline).
    Returns:
        ``(xyz [N, 3] float64 metres, valid [N] bool)``; rows with ``valid``
        False hold zeros.

    Example:
        >>> cal = StereoCalibration(fx=100.0, fy=100.0, cx=1.0, cy=1.0, baseline_m=0.1)
        >>> xyz, ok = lift_to_3d(np.array([[2.0, 1.0]]), np.full((3, 4), 4.0), cal)
        >>> xyz.round(4).tolist(), ok.tolist()
        ([[0.025, 0.0, 2.5]], [True])
    """
    d, valid = sample_disparity(points_xy, disparity, min_disparity_px, discontinuity_abs_px, discontinuity_rel)
    xyz = backproject(points_xy, d, calib)
    xyz[~valid] = 0.0
    return xyz, valid


def _still(prev: np.ndarray, cur: np.ndarray, max_diff: float) -> bool:
    """Whether ``[H, W]`` uint8 ``cur`` repeats ``prev`` (mean absolute difference at most
    ``max_diff`` grey levels) and ``prev`` has texture to tell (1 % of its pixels with a
    horizontal step of 2 grey levels or more): a flat image says nothing about the motion."""
    if float(np.mean(np.abs(cur.astype(np.int16) - prev))) > max_diff:
        return False
    return float(np.mean(np.abs(np.diff(prev.astype(np.int16), axis=1)) >= 2)) >= 0.01


def _lk_params(width: int, config: VOConfig) -> dict[str, object]:
    """Pyramidal LK settings; the window is ``config.lk_window_px`` or about 1/40 of ``width``."""
    win = config.lk_window_px or int(np.clip(round(width / 40) | 1, 9, 31))
    return dict(
        winSize=(win, win), maxLevel=config.lk_levels,
        criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    )


def _track_forward_backward(
    a: np.ndarray, b: np.ndarray, pts: np.ndarray, config: VOConfig, guess: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Pyramidal LK of ``pts [N, 2]`` from image ``a`` into ``b`` and back.

    With ``guess [N, 2]`` the forward track starts there and the backward one at ``pts``
    (``OPTFLOW_USE_INITIAL_FLOW``); without, each starts where its input points are.
    Returns ``(tracked [N, 2] float64, ok [N] bool)``: both tracks succeeded, the round
    trip returns within ``config.fb_max_px`` and the tracked point lies inside ``b``.
    """
    params = _lk_params(a.shape[1], config)
    p0 = np.asarray(pts, dtype=np.float32).reshape(-1, 1, 2)
    if guess is None:
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, None, **params)
        back, st0, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, **params)
    else:
        init = np.asarray(guess, dtype=np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, init, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **params)
        back, st0, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, p0.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **params)
    q = p1.reshape(-1, 2).astype(np.float64)
    h, w = b.shape[:2]
    ok = (
        (st1.reshape(-1) == 1) & (st0.reshape(-1) == 1)
        & (np.linalg.norm((back - p0).reshape(-1, 2), axis=1) <= config.fb_max_px)
        & (q[:, 0] >= 0) & (q[:, 1] >= 0) & (q[:, 0] <= w - 1) & (q[:, 1] <= h - 1)
    )
    return q, ok


def _local_contrast(gray: np.ndarray, window: int) -> np.ndarray:
    """``[H, W]`` uint8 with each pixel's local mean removed and local standard deviation divided
    out (box window ``window``), mapped to ``128 + 32 z``: left and right views whose gain and
    offset differ (cameras never match exactly) look alike to Lucas-Kanade after it."""
    g = gray.astype(np.float32)
    mean = cv2.blur(g, (window, window), borderType=cv2.BORDER_REFLECT)
    var = cv2.blur(g * g, (window, window), borderType=cv2.BORDER_REFLECT) - mean * mean
    z = (g - mean) / np.sqrt(np.maximum(var, 0.0) + 1.0)
    return np.clip(128.0 + 32.0 * z, 0, 255).astype(np.uint8)


def refine_disparity_at_points(
    left: np.ndarray,
    right: np.ndarray,
    points_xy: np.ndarray,
    d_guess: np.ndarray,
    config: VOConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Re-measure the disparity of left-image points by matching them in the right image.

    Each point ``(x, y)`` is tracked by pyramidal Lucas-Kanade from the left into the
    right image, starting at ``(x - d_guess, y)``, and back again, both images first
    normalised for local contrast (the views' gain and offset differ). A match counts when
    both tracks succeed, the round trip returns within ``fb_max_px``, the match lies on
    the same row (``|y_r - y| <= stereo_max_dy_px``) and ``d = x - x_r`` is within
    ``max(stereo_max_change_abs_px, stereo_max_change_rel * d_guess)`` of the guess and
    above ``min_disparity_px``.

    Args:
        left, right: ``[H, W]`` uint8 grey (or ``[H, W, 3]`` RGB) rectified pair.
        points_xy: ``[N, 2]`` left-image points.
        d_guess: ``[N]`` predicted disparities, pixels (> 0).
        config: thresholds (default :class:`VOConfig`).
    Returns:
        ``(d [N] float64, ok [N] bool)``; ``d`` is ``d_guess`` where not ``ok``.
    """
    cfg = config or VOConfig()
    lg, rg = _to_gray(left, "refine_disparity_at_points: left"), _to_gray(right, "refine_disparity_at_points: right")
    if lg.shape != rg.shape:
        raise ValueError(f"refine_disparity_at_points: left {list(lg.shape)} and right {list(rg.shape)} differ")
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    guess = np.asarray(d_guess, dtype=np.float64).reshape(-1)
    if len(guess) != len(pts):
        raise ValueError(f"refine_disparity_at_points: {len(pts)} points but {len(guess)} disparities")
    if len(pts) == 0:
        return guess.copy(), np.zeros(0, dtype=bool)
    window = int(_lk_params(lg.shape[1], cfg)["winSize"][0])  # type: ignore[index]
    lg, rg = _local_contrast(lg, window), _local_contrast(rg, window)
    start = np.stack([pts[:, 0] - guess, pts[:, 1]], axis=-1)
    p1, tracked = _track_forward_backward(lg, rg, pts, cfg, guess=start)
    d = pts[:, 0] - p1[:, 0]
    ok = (
        tracked
        & (np.abs(p1[:, 1] - pts[:, 1]) <= cfg.stereo_max_dy_px)
        & (np.abs(d - guess) <= np.maximum(cfg.stereo_max_change_abs_px, cfg.stereo_max_change_rel * guess))
        & (d > cfg.min_disparity_px)
    )
    return np.where(ok, d, guess), ok


class VisualOdometry:
    """Frame-to-frame stereo visual odometry (tracking + depth lifting + PnP RANSAC).

    Stateless apart from its :class:`VOConfig`: :meth:`estimate` is a pure
    function of its arguments.

    Example:
        >>> vo = VisualOdometry()
        >>> est = vo.estimate(prev_left, prev_disparity, cur_left, calib)  # doctest: +SKIP
        >>> est.ok, est.T_cur_prev.shape  # doctest: +SKIP
        (True, (4, 4))
    """

    def __init__(self, config: VOConfig | None = None) -> None:
        self.config = config or VOConfig()

    # -- matching -----------------------------------------------------------------------------
    def _match_lk(self, prev: np.ndarray, cur: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        p0 = cv2.goodFeaturesToTrack(
            prev, maxCorners=cfg.max_features, qualityLevel=cfg.corner_quality,
            minDistance=cfg.min_corner_distance_px, blockSize=5,
        )
        if p0 is None or len(p0) == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        p0 = p0.reshape(-1, 2).astype(np.float32)
        q, keep = _track_forward_backward(prev, cur, p0, cfg)
        return p0[keep].astype(np.float64), q[keep]

    def _match_orb(self, prev: np.ndarray, cur: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        orb = cv2.ORB_create(nfeatures=cfg.max_features, edgeThreshold=15, patchSize=15, fastThreshold=5)
        k0, d0 = orb.detectAndCompute(prev, None)
        k1, d1 = orb.detectAndCompute(cur, None)
        if d0 is None or d1 is None or len(k0) < 2 or len(k1) < 2:
            return np.zeros((0, 2)), np.zeros((0, 2))
        bf = cv2.BFMatcher(cv2.NORM_HAMMING)
        fwd = bf.knnMatch(d0, d1, k=2)
        best_back = {m.queryIdx: m.trainIdx for m in bf.match(d1, d0)}
        pairs = [
            (m.queryIdx, m.trainIdx)
            for m, n in (p for p in fwd if len(p) == 2)
            if m.distance < cfg.orb_ratio * n.distance and best_back.get(m.trainIdx) == m.queryIdx
        ]
        if not pairs:
            return np.zeros((0, 2)), np.zeros((0, 2))
        a = np.array([k0[i].pt for i, _ in pairs], dtype=np.float64)
        b = np.array([k1[j].pt for _, j in pairs], dtype=np.float64)
        return a, b

    # -- estimation ---------------------------------------------------------------------------
    def estimate(
        self,
        prev_left: np.ndarray,
        prev_disparity: np.ndarray,
        cur_left: np.ndarray,
        calib: StereoCalibration,
        prev_right: np.ndarray | None = None,
        cur_right: np.ndarray | None = None,
    ) -> PoseEstimate:
        """Rigid motion of the left camera from the previous frame to the current one.

        Features and PnP first; when they fail and ``direct_fallback`` is on, the
        photometric alignment of :func:`~tcstereo_cli.geometry.direct_alignment.align_direct`
        (``method="direct"`` in the result, PnP's reason in ``pnp_reason``).

        Args:
            prev_left: ``[H, W, 3]`` uint8 RGB (or ``[H, W]`` grey) previous left image.
            prev_disparity: ``[H, W]`` float disparity of the previous left image,
                pixels, 0 = invalid (the previous prediction, or ground truth).
            cur_left: current left image, same shape as ``prev_left``.
            calib: calibration of these images (``fx, fy, cx, cy`` in pixels, ``baseline_m``).
            prev_right: the previous right image (same shape), or None. With it (and
                ``stereo_refine``) the lifted points' disparities are re-measured by
                left-right matching (:func:`refine_disparity_at_points`); points that do
                not match are dropped when at least half of them match, and keep their
                predicted disparity otherwise.
            cur_right: the current right image (same shape), or None; the direct
                alignment uses it as a second view.
        Returns:
            :class:`PoseEstimate`; ``T_cur_prev`` maps previous-camera points to
            the current camera frame. Never raises on hard content (flat images,
            too few tracks): that is ``ok=False`` with a reason.
        Raises:
            ValueError: images or disparity of mismatching / wrong shapes.
        """
        prev = _to_gray(prev_left, "estimate: prev_left")
        cur = _to_gray(cur_left, "estimate: cur_left")
        disp = np.asarray(prev_disparity)
        if cur.shape != prev.shape or disp.shape != prev.shape:
            raise ValueError(
                "estimate: prev_left, cur_left and prev_disparity must share [H, W], got "
                f"{list(np.shape(prev_left))}, {list(np.shape(cur_left))} and {list(disp.shape)}"
            )
        for name, img in (("prev_right", prev_right), ("cur_right", cur_right)):
            if img is not None and np.shape(img)[:2] != prev.shape:
                raise ValueError(f"estimate: {name} must be {list(prev.shape)}, got {list(np.shape(img))}")
        if _still(prev, cur, self.config.static_max_diff):
            return PoseEstimate(np.eye(4), 0, 0, 0, 0.0, True, "", method="static")
        est = self._estimate_pnp(prev, disp, cur, calib, prev_right)
        if est.ok or not self.config.direct_fallback:
            return est
        right, prev_r = (None if img is None else _to_gray(img, "estimate: right") for img in (cur_right, prev_right))
        direct = align_direct(prev, disp, cur, calib, right, prev_r, config=self.config.direct)
        problem = direct.reason if not direct.ok else _implausible(direct.T_cur_prev, calib, self.config)
        if problem:
            return replace(est, reason=f"{est.reason}; {problem}")
        return replace(est, T_cur_prev=direct.T_cur_prev, ok=True, reason="", method="direct", pnp_reason=est.reason)

    def _estimate_pnp(
        self,
        prev: np.ndarray,
        disp: np.ndarray,
        cur: np.ndarray,
        calib: StereoCalibration,
        prev_right: np.ndarray | None,
    ) -> PoseEstimate:
        """Features, lifting and PnP on ``[H, W]`` uint8 grey images (see :meth:`estimate`)."""
        cfg = self.config
        identity = np.eye(4)

        def fail(reason: str, n_m: int, n_l: int = 0, n_i: int = 0, rmse: float = float("nan")) -> PoseEstimate:
            return PoseEstimate(identity, n_m, n_l, n_i, rmse, False, reason)

        p_prev, p_cur = self._match_lk(prev, cur) if cfg.tracker == "lk" else self._match_orb(prev, cur)
        n_matches = len(p_prev)
        if n_matches < cfg.min_inliers:
            return fail(f"too few feature matches ({n_matches} < {cfg.min_inliers}): too little texture?", n_matches)

        d, valid = sample_disparity(p_prev, disp, cfg.min_disparity_px, cfg.discontinuity_abs_px, cfg.discontinuity_rel)
        if prev_right is not None and cfg.stereo_refine:
            d_ref, matched = refine_disparity_at_points(prev, prev_right, p_prev[valid], d[valid], cfg)
            d[valid] = d_ref
            if matched.size and matched.mean() >= 0.5:
                # Most points re-matched: the few that did not are suspect (occluded in the
                # right view, or on a repetitive texture) and are dropped. When most fail, the
                # view pair itself is hard (low texture, blur) and the predicted disparity is
                # kept for them rather than losing most of the points.
                valid[np.flatnonzero(valid)[~matched]] = False
        obj, img = backproject(p_prev[valid], d[valid], calib), p_cur[valid]
        n_lifted = len(obj)
        if n_lifted < cfg.min_inliers:
            return fail(f"too few matches with valid depth ({n_lifted} < {cfg.min_inliers})", n_matches, n_lifted)

        K = calib.K
        try:
            found, rvec, tvec, idx = cv2.solvePnPRansac(
                obj, img, K, None, iterationsCount=cfg.ransac_iterations,
                reprojectionError=cfg.ransac_reproj_px, confidence=cfg.ransac_confidence,
                flags=cv2.SOLVEPNP_AP3P,
            )
        except cv2.error as exc:  # degenerate configurations can make the minimal solver throw
            return fail(f"PnP failed: {str(exc).splitlines()[0]}", n_matches, n_lifted)
        if not found or idx is None or len(idx) < 4:
            return fail("PnP RANSAC found no solution", n_matches, n_lifted)

        inl = idx.reshape(-1)
        # Refine on the inliers, then re-select them with the refined pose. The threshold shrinks
        # to ``refine_residual_factor`` x the median inlier residual (never above the RANSAC one):
        # tracks biased by a tenth of a pixel (windows straddling a depth edge) are gross for the
        # pose although within the RANSAC threshold.
        for _ in range(3):
            rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, None, rvec, tvec)
            proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
            err = np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)
            thr = min(cfg.ransac_reproj_px, cfg.refine_residual_factor * float(np.median(err[inl])))
            new_inl = np.flatnonzero(err <= thr)
            if len(new_inl) < max(4, cfg.min_inliers):
                break
            inl = new_inl
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], K, None, rvec, tvec)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
        err = np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)
        inl = np.flatnonzero(err <= cfg.ransac_reproj_px)  # the reported inliers: final pose, fixed threshold
        n_inl = len(inl)
        rmse = float(np.sqrt(np.mean(err[inl] ** 2))) if n_inl else float("nan")
        R, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)

        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            return fail("degenerate PnP solution (non-finite pose)", n_matches, n_lifted, n_inl, rmse)
        needed = max(cfg.min_inliers, int(np.ceil(cfg.min_inlier_ratio * n_lifted)))
        if n_inl < needed:
            return fail(
                f"too few PnP inliers ({n_inl} of {n_lifted} lifted matches, need {needed})",
                n_matches, n_lifted, n_inl, rmse,
            )
        h, w = prev.shape
        spread = img[inl].std(axis=0) / np.array([w, h])
        if np.any(spread < cfg.min_spread):
            return fail(
                f"degenerate: inliers bunched in a small image region (spread {spread[0]:.3f} x {spread[1]:.3f})",
                n_matches, n_lifted, n_inl, rmse,
            )
        z_cur = obj[inl] @ R[2] + t[2]
        if np.mean(z_cur > 0) < 0.99:
            return fail("degenerate PnP solution (inlier points behind the camera)", n_matches, n_lifted, n_inl, rmse)
        if rmse > cfg.max_rmse_px:
            return fail(f"inlier reprojection RMSE {rmse:.2f} px > {cfg.max_rmse_px} px", n_matches, n_lifted, n_inl, rmse)
        problem = _implausible(make_pose(R, t), calib, cfg)
        if problem:
            return fail(problem, n_matches, n_lifted, n_inl, rmse)
        return PoseEstimate(make_pose(R, t), n_matches, n_lifted, n_inl, rmse, True, "")


def _implausible(T_cur_prev: np.ndarray, calib: StereoCalibration, cfg: VOConfig) -> str:
    """``""``, or why a motion ``[4, 4]`` is an implausible jump for one frame."""
    angle = rotation_angle_deg(T_cur_prev[:3, :3])
    if angle > cfg.max_rotation_deg:
        return f"implausible jump: rotation {angle:.1f} deg > {cfg.max_rotation_deg} deg per frame"
    # The camera's displacement is |R^T t| = |t|.
    dist = float(np.linalg.norm(T_cur_prev[:3, 3]))
    limit = cfg.max_translation_baselines * calib.baseline_m
    if dist > limit:
        return (f"implausible jump: translation {dist:.3f} m > {cfg.max_translation_baselines} baselines "
                f"({limit:.3f} m) per frame")
    return ""


@dataclass(frozen=True)
class TrajectoryMark:
    """Where an :class:`OnlineTrajectory` stood after a frame (:meth:`OnlineTrajectory.mark`), taken
    without a copy: the lengths of its lists, which only grow until :meth:`OnlineTrajectory.reset`,
    and its last accepted motion (``[4, 4]`` float64 ``T_prev_cur``, replaced, never changed in
    place) and failures in a row; :meth:`OnlineTrajectory.to_dict` gives the trajectory as it stood."""

    poses: int
    failures: int
    direct_frames: int
    step: np.ndarray | None
    failed_in_row: int


@dataclass
class OnlineTrajectory:
    """Chains frame-to-frame motions into camera-to-world poses ``T_world_cam``.

    The world frame is the first frame's left camera. Each :meth:`update`
    appends the pose of one frame:

    * the first frame (``estimate=None``): the identity, returned;
    * a good estimate: ``T_world_cur = T_world_prev @ inv(T_cur_prev)``, returned; one
      made by the direct alignment is also recorded in :attr:`direct_frames`;
    * a failed estimate (``ok=False``): the failure is recorded in :attr:`failures`
      and ``None`` is returned, so the caller runs that frame in single-frame mode.
      The trajectory still gets a pose for the frame: the last accepted motion
      repeated (constant velocity), for at most ``max_extrapolated`` failures in a
      row; after that, and when no motion has been accepted yet, the pose is held.
      The next frame's estimate is measured against this frame's images and chained
      onto that pose.

    A camera rarely stops or turns within the one frame its texture is lost, so the
    constant-velocity guess costs a fraction of a step where holding the pose costs a
    whole step of error; a static camera (last motion the identity) stays exact.
    A long run of failures is not extrapolated further: the guess would drift without
    bound.

    Call :meth:`reset` to start a new stream.
    """

    max_extrapolated: int = 5
    poses: list[np.ndarray] = field(default_factory=list)
    frame_indices: list[int] = field(default_factory=list)
    failures: list[dict[str, object]] = field(default_factory=list)
    direct_frames: list[dict[str, object]] = field(default_factory=list)
    _step: np.ndarray | None = field(default=None, repr=False)  # last accepted motion, T_prev_cur
    _failed_in_row: int = field(default=0, repr=False)

    def reset(self) -> None:
        """Forget every pose: the next :meth:`update` is a first frame again."""
        self.poses.clear()
        self.frame_indices.clear()
        self.failures.clear()
        self.direct_frames.clear()
        self._step, self._failed_in_row = None, 0

    def update(self, estimate: PoseEstimate | None, frame_index: int | None = None) -> np.ndarray | None:
        """Append the pose of the next frame.

        Args:
            estimate: ``None`` for the first frame, else the frame's :class:`PoseEstimate`.
            frame_index: the input frame index recorded with the pose (default:
                one more than the last, starting at 0).
        Returns:
            ``[4, 4]`` float64 ``T_world_cam`` of this frame, or ``None`` when the
            estimate failed (the caller then runs this frame single-frame; the pose
            written for it is ``poses[-1]``).
        Raises:
            ValueError: ``estimate=None`` after the first frame, or a first frame
                given an estimate (there is no previous frame to move from).
        """
        index = (self.frame_indices[-1] + 1 if self.frame_indices else 0) if frame_index is None else int(frame_index)
        if not self.poses:
            if estimate is not None:
                raise ValueError("OnlineTrajectory.update: the first frame takes estimate=None (no previous frame)")
            pose: np.ndarray | None = np.eye(4)
            written = np.eye(4)
        elif estimate is None:
            raise ValueError("OnlineTrajectory.update: estimate=None is only valid for the first frame")
        elif estimate.ok:
            T = np.asarray(estimate.T_cur_prev, dtype=np.float64)
            if T.shape != (4, 4):
                raise ValueError(f"OnlineTrajectory.update: T_cur_prev must be [4, 4], got {list(T.shape)}")
            self._step, self._failed_in_row = invert_pose(T), 0
            if estimate.method == "direct":
                self.direct_frames.append({"frame": index, "pnp_reason": estimate.pnp_reason})
            pose = self.poses[-1] @ self._step
            written = pose
        else:
            pose = None
            self._failed_in_row += 1
            step = self._step if self._failed_in_row <= self.max_extrapolated else None
            written = self.poses[-1].copy() if step is None else self.poses[-1] @ step
            self.failures.append(
                {"frame": index, **estimate.to_dict(), "pose": "held" if step is None else "constant velocity"}
            )
        self.poses.append(written)
        self.frame_indices.append(index)
        return None if pose is None else pose.copy()

    def mark(self) -> TrajectoryMark:
        """Where the trajectory stands now, for :meth:`to_dict` later (valid until :meth:`reset`)."""
        return TrajectoryMark(len(self.poses), len(self.failures), len(self.direct_frames), self._step,
                              self._failed_in_row)

    def to_dict(self, mark: TrajectoryMark | None = None) -> dict[str, object]:
        """The trajectory as it stood at ``mark`` (default: now) as plain values, for a resume point
        (:mod:`~tcstereo_cli.resume_point`): ``{"max_extrapolated": int, "poses": [N, 4, 4] float64,
        "frame_indices": [N] int64, "failures": [dict, ...], "direct_frames": [dict, ...], "step":
        [4, 4] float64 or None, "failed_in_row": int}``; :meth:`from_dict` makes it again.

        Raises:
            ValueError: a mark taken before a :meth:`reset` (the lists are shorter than it says).
        """
        at = self.mark() if mark is None else mark
        if at.poses > len(self.poses) or at.failures > len(self.failures) or at.direct_frames > len(self.direct_frames):
            raise ValueError("OnlineTrajectory.to_dict: the mark is of a trajectory reset since")
        poses = np.stack(self.poses[: at.poses]) if at.poses else np.zeros((0, 4, 4))
        return {"max_extrapolated": self.max_extrapolated, "poses": poses,
                "frame_indices": np.asarray(self.frame_indices[: at.poses], dtype=np.int64),
                "failures": [dict(f) for f in self.failures[: at.failures]],
                "direct_frames": [dict(f) for f in self.direct_frames[: at.direct_frames]],
                "step": at.step, "failed_in_row": at.failed_in_row}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> "OnlineTrajectory":
        """The trajectory :meth:`to_dict` gave (its arrays as arrays or tensors).

        Raises:
            ValueError: ``data`` is not what :meth:`to_dict` gives.
        """
        try:
            poses = saved_array(data["poses"], np.float64, (None, 4, 4), "trajectory.poses")
            indices = saved_array(data["frame_indices"], np.int64, (len(poses),), "trajectory.frame_indices")
            step = None if data["step"] is None else saved_array(data["step"], np.float64, (4, 4), "trajectory.step")
            lists = [data["failures"], data["direct_frames"]]
            counts = [data["max_extrapolated"], data["failed_in_row"]]
        except KeyError as err:
            raise ValueError(f"trajectory: {err} is missing") from None
        if not all(isinstance(v, list) and all(isinstance(f, dict) for f in v) for v in lists):
            raise ValueError("trajectory: failures and direct_frames must be lists of dicts")
        if not all(type(v) is int and v >= 0 for v in counts):
            raise ValueError("trajectory: max_extrapolated and failed_in_row must be whole numbers >= 0")
        return cls(max_extrapolated=counts[0], poses=[np.array(T) for T in poses],
                   frame_indices=[int(i) for i in indices], failures=[dict(f) for f in lists[0]],
                   direct_frames=[dict(f) for f in lists[1]], _step=None if step is None else np.array(step),
                   _failed_in_row=counts[1])

    def as_array(self) -> np.ndarray:
        """All poses so far, ``[N, 4, 4]`` float64 ``T_world_cam``."""
        return np.stack(self.poses) if self.poses else np.zeros((0, 4, 4))

    def as_trajectory(self, fps: float = 1.0, timestamps: np.ndarray | None = None) -> Trajectory:
        """The poses as an ``io.poses.Trajectory``.

        Args:
            fps: without ``timestamps``, pose times are ``frame_index / fps`` seconds.
            timestamps: ``[N]`` seconds of every input frame (indexed by frame index), or None.
        """
        if not fps > 0:
            raise ValueError(f"OnlineTrajectory: fps must be positive, got {fps!r}")
        index = np.asarray(self.frame_indices, dtype=np.int64)
        if timestamps is not None:
            return Trajectory(self.as_array(), np.asarray(timestamps, dtype=np.float64)[index])
        return Trajectory(self.as_array(), index.astype(np.float64) / float(fps))

    def write(
        self,
        out_dir: str | Path,
        fps: float = 1.0,
        timestamps: np.ndarray | None = None,
        to_camera: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> tuple[Path, Path]:
        """Write ``out_dir/poses_tum.txt`` and ``out_dir/poses_kitti.txt`` as one set
        (:func:`~tcstereo_cli.io.poses.write_pose_files`: a refusal, such as a frame without a
        pose, which only the KITTI file refuses, or a fault leaves neither written).

        TUM timestamps are those of :meth:`as_trajectory`.
        Args:
            to_camera: maps the ``[N, 4, 4]`` poses before they are written (the rectified
                camera's poses to the physical camera's: ``Rectification.camera_poses``), or None.
        Returns:
            the two paths written.
        """
        out = Path(out_dir)
        tum, kitti = out / "poses_tum.txt", out / "poses_kitti.txt"
        traj = self.as_trajectory(fps, timestamps)
        if to_camera is not None:
            traj = Trajectory(to_camera(traj.T_world_cam), traj.timestamps)
        return write_pose_files(tum, kitti, traj)
