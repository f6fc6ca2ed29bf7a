"""Direct (photometric) frame-to-frame motion on high-gradient pixels.

The second estimator of ``--poses auto``, used when feature tracking and PnP fail
(``geometry/visual_odometry.py``): on frames with almost no corners, such as a
texture-less wall, the intensity edges that remain (object outlines, creases,
shading) still fix the motion. The previous left image's pixels of high gradient
are lifted to 3-D with the previous disparity and the rigid motion ``T_cur_prev``
is found that makes them look the same in the current left image and, when
given, the current right image (a second view at a known offset):

    r_i = I_cur(pi(T X_i - o)) - (I_prev(x_i) + b),      o = (0, 0, 0) or (B, 0, 0)

minimised over ``T`` (left-multiplied se(3) increments) and a brightness offset
``b`` by Levenberg-Marquardt with Huber weights, coarse to fine over an image
pyramid (the coarsest about 40 px wide, so motions of tens of pixels converge
from the identity). No brightness *gain* is fitted: on scenes of flat regions a
lower gain pulls the prediction towards the mean and "explains" misaligned
edges (measured: on rendered flat-shaded planes the fitted gain settled at 0.6;
on a generated frame facing a bare wall, fitting it left the motion 5 cm off, 1.4
cm without).
The right camera's gain and bias relative to the left one are a property of the
rig; they are measured on the previous stereo pair and undone in the current
right image, so one offset ``b`` serves both views.

The self-check: enough points stay in view, the previous image's pixels correlate
with the current images where the motion puts them (``min_correlation``: not on
noise), and the final mean absolute residual must be at most
``max_residual_ratio`` of the residual with no motion (an alignment that explains
little, as after a cut, fails);
:class:`~tcstereo_cli.geometry.visual_odometry.VisualOdometry` then applies
PnP's plausibility limits.

Conventions as in ``geometry/camera.py`` and ``geometry/pose.py``. Pyramid
level ``l`` halves the image ``l`` times with ``cv2.pyrDown``, whose pixel
``(u, v)`` sits at full-resolution pixel ``(2^l u, 2^l v)``: the intrinsics of
level ``l`` are ``fx / 2^l, fy / 2^l, cx / 2^l, cy / 2^l``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tcstereo_cli.geometry.camera import StereoCalibration

#: a pixel is usable when its disparity exceeds this, pixels
MIN_DISPARITY_PX = 1.0

__all__ = ["DirectConfig", "DirectResult", "align_direct", "stereo_photometry"]


@dataclass(frozen=True)
class DirectConfig:
    """Options of :func:`align_direct`.

    Attributes:
        min_gradient: smallest intensity gradient of a selected pixel, grey levels per pixel.
        max_points: most pixels selected per pyramid level (the strongest gradients).
        coarsest_width_px: the pyramid stops at the first level at most this wide.
        iterations: most Levenberg-Marquardt iterations per level.
        huber_k: Huber threshold in robust sigmas (1.345: 95 % efficiency on Gaussian noise).
        min_points: fewest selected pixels in view at the finest level.
        min_in_view: fewest selected pixels in view at the finest level, as a fraction.
        max_residual_ratio: largest final mean absolute residual as a fraction of the one with
            no motion. Measured: 0.10-0.31 where the alignment converged (rendered scenes,
            the generated 640x480 sequences; the 0.31 on a wall with a few edges, 8 cm off),
            0.85 on two frames of independent noise, 0.95 for a cut to another scene.
        min_motion_px: below this mean image motion of the points the residual-ratio check is
            waived (a nearly static camera leaves the residual as it is); such a small motion
            must then explain the images to ``max_static_residual`` grey levels (mean absolute),
            or a frame with nothing in common, such as a flat one, would pass as a still camera.
        max_static_residual: see ``min_motion_px``.
        min_correlation: smallest zero-mean normalised correlation of the previous image's pixels
            with the current images where the motion puts them. The residual ratio alone let a
            frame of pure noise through (0.42: the robust fit finds a motion that halves the
            residual of unrelated images); its correlation was 0.01-0.04. Measured where the
            views are of one scene: 0.79-0.98 on the 88 accepted of 95 pairs of five generated
            640x480 sequences (easy and hard, including the bare wall of hard-9714), 0.67 the
            lowest among those the residual check failed (``scripts/direct_correlation.py``).
        min_width_px: frames narrower than this are not aligned (``ok=False``). A step of a few
            centimetres moves their pixels by a fraction of one, where the residual check is
            waived (``min_motion_px``) and too few pixels fix the motion against the disparity's
            error. Measured with ``tcstereo run --poses auto`` on a generated ``easy`` sequence
            (320x240, 10 frames, steps of 12-17 mm) at ``--scale`` 0.1 / 0.15 / 0.2 / 0.25 / 0.3
            (32 / 48 / 64 / 80 / 96 px wide), where PnP found too few corners and the direct
            alignment gave 9 / 9 / 9 / 9 / 6 of the 9 motions: RPE 173 / 40.6 / 28.8 / 13.6 / 19.4 %
            (32 px: 1.7-5 times the step; 128 px, PnP: 7.6 %).
    """

    min_gradient: float = 2.0
    max_points: int = 4000
    coarsest_width_px: int = 40
    iterations: int = 30
    huber_k: float = 1.345
    min_points: int = 300
    min_in_view: float = 0.3
    max_residual_ratio: float = 0.5
    min_motion_px: float = 1.0
    max_static_residual: float = 10.0
    min_correlation: float = 0.3
    min_width_px: int = 80


@dataclass(frozen=True)
class DirectResult:
    """Outcome of :func:`align_direct`.

    Attributes:
        T_cur_prev: ``[4, 4]`` float64, previous-camera points to the current camera frame.
        n_points: selected pixels in view at the finest level (both views counted).
        in_view: their fraction of the selected ones.
        residual: final mean absolute residual at the finest level, grey levels.
        residual_static: the same with no motion (``T = I``, ``b = 0``).
        motion_px: mean image displacement of the selected pixels under ``T_cur_prev``.
        ok: whether the self-check passed; reason: ``""`` or what failed.
        correlation: zero-mean normalised correlation, at the finest level, of the previous
            image at the selected pixels with the current images where ``T_cur_prev`` puts them.
    """

    T_cur_prev: np.ndarray
    n_points: int
    in_view: float
    residual: float
    residual_static: float
    motion_px: float
    ok: bool
    reason: str = ""
    correlation: float = float("nan")


def _smooth_disparity(disparity: np.ndarray) -> np.ndarray:
    """``[H, W]`` bool: the disparity is valid and no depth edge lies within 2 pixels (the 5x5
    spread is at most ``max(1 px, 10 %)``). Pixels on a depth edge mix two surfaces that move
    differently, so neither estimate uses them."""
    kernel = np.ones((5, 5), np.uint8)
    spread = cv2.dilate(disparity, kernel) - cv2.erode(disparity, kernel)
    return (disparity > MIN_DISPARITY_PX) & (spread <= np.maximum(1.0, 0.1 * disparity))


def stereo_photometry(left: np.ndarray, right: np.ndarray, disparity: np.ndarray) -> tuple[float, float]:
    """``(gain, bias)`` with ``right(x - d, y) ~ gain * left(x, y) + bias`` over the pixels of
    valid, smooth disparity: a robust line fit (least squares, then again on the pixels within
    2.5 robust sigmas, at least 1.25 grey levels). ``(1, 0)`` when fewer than 100 pixels qualify.

    Args:
        left, right: ``[H, W]`` grey images of one rectified pair.
        disparity: ``[H, W]`` float disparity of the left image, pixels, 0 = invalid.
    """
    left = np.asarray(left, dtype=np.float32)
    right = np.asarray(right, dtype=np.float32)
    disp = np.asarray(disparity, dtype=np.float32)
    h, w = left.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    xr = xs - disp
    ok = _smooth_disparity(disp) & (xr >= 0) & (xr <= w - 1)
    if ok.sum() < 100:
        return 1.0, 0.0
    sampled = cv2.remap(right, xr, ys, cv2.INTER_LINEAR)[ok].astype(np.float64)
    ref = left[ok].astype(np.float64)
    keep = np.ones(ref.size, bool)
    for _ in range(2):
        A = np.stack([ref[keep], np.ones(int(keep.sum()))], axis=1)
        gain, bias = np.linalg.lstsq(A, sampled[keep], rcond=None)[0]
        r = sampled - (gain * ref + bias)
        keep = np.abs(r) <= 2.5 * max(_robust_sigma(r), 0.5)
    if not (np.isfinite(gain) and gain > 0.1):
        return 1.0, 0.0
    return float(gain), float(bias)


def _se3_exp(xi: np.ndarray) -> np.ndarray:
    """``[4, 4]`` rigid transform of ``xi = (w [3] rotation vector, v [3] translation)``
    (rotation and translation applied separately; exact enough for small increments)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(xi[:3], dtype=np.float64).reshape(3, 1))[0]
    T[:3, 3] = xi[3:6]
    return T


def _gradients(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference-like Sobel gradients ``(gx, gy)`` in grey levels per pixel."""
    return (cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3) / 8.0, cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3) / 8.0)


def _pyramid(img: np.ndarray, levels: int) -> list[np.ndarray]:
    out = [img.astype(np.float32)]
    for _ in range(levels - 1):
        out.append(cv2.pyrDown(out[-1]))
    return out


def _lift_level(
    prev: np.ndarray, disparity: np.ndarray, smooth: np.ndarray, scale: int, calib: StereoCalibration,
    config: DirectConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz [N, 3] metres, I_prev [N])`` of the strongest-gradient pixels of one pyramid level
    whose full-resolution pixel is ``smooth`` (see :func:`_smooth_disparity`)."""
    gx, gy = _gradients(prev)
    mag = np.hypot(gx, gy)
    h, w = prev.shape
    ys, xs = np.mgrid[0:h, 0:w]
    fy_, fx_ = np.minimum(ys * scale, disparity.shape[0] - 1), np.minimum(xs * scale, disparity.shape[1] - 1)
    d = disparity[fy_, fx_]
    ok = smooth[fy_, fx_] & (mag >= config.min_gradient)
    ok[:2], ok[-2:], ok[:, :2], ok[:, -2:] = False, False, False, False
    idx = np.flatnonzero(ok)
    if idx.size > config.max_points:
        idx = idx[np.argsort(-mag.ravel()[idx], kind="stable")[: config.max_points]]
    y, x = np.unravel_index(idx, prev.shape)
    z = calib.fx * calib.baseline_m / d[y, x].astype(np.float64)
    xf, yf = x * scale, y * scale
    xyz = np.stack([(xf - calib.cx) / calib.fx * z, (yf - calib.cy) / calib.fy * z, z], axis=1)
    return xyz, prev[y, x].astype(np.float64)


class _Level:
    """One pyramid level's residuals and Jacobians for the views ``[left, (right)]``."""

    def __init__(self, xyz: np.ndarray, i_prev: np.ndarray, views: list[np.ndarray], scale: int,
                 calib: StereoCalibration) -> None:
        n = len(xyz)
        self.xyz = np.concatenate([xyz] * len(views))
        self.i_prev = np.concatenate([i_prev] * len(views))
        self.offset = np.zeros((n * len(views), 3))
        self.offset[n:, 0] = calib.baseline_m  # the right camera sits at +B along x
        self.row = np.repeat(np.arange(len(views)), n)
        self.h, self.w = views[0].shape
        # views stacked vertically: one remap samples both
        self.image = np.concatenate(views, axis=0)
        self.gx, self.gy = (np.concatenate(g, axis=0) for g in zip(*(_gradients(v) for v in views)))
        self.f = np.array([calib.fx, calib.fy]) / scale
        self.c = np.array([calib.cx, calib.cy]) / scale

    def project(self, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(camera points [M, 3], pixels [M, 2], in view [M] bool)`` under ``T``."""
        cam = self.xyz @ T[:3, :3].T + T[:3, 3] - self.offset
        z = np.where(cam[:, 2] > 1e-6, cam[:, 2], 1e-6)
        uv = cam[:, :2] / z[:, None] * self.f + self.c
        inside = (cam[:, 2] > 0.05) & (uv[:, 0] > 1) & (uv[:, 0] < self.w - 2) & (uv[:, 1] > 1) & (uv[:, 1] < self.h - 2)
        return cam, uv, inside

    def _sample(self, img: np.ndarray, uv: np.ndarray, row: np.ndarray) -> np.ndarray:
        mx = uv[:, 0].astype(np.float32).reshape(-1, 1)
        my = (uv[:, 1] + row * self.h).astype(np.float32).reshape(-1, 1)
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1).astype(np.float64)

    def residuals(self, T: np.ndarray, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(residuals [M], in view [M] bool, camera points [M, 3], pixels [M, 2])`` under ``T``
        and brightness offset ``b``."""
        cam, uv, inside = self.project(T)
        r = self._sample(self.image, uv, self.row) - (self.i_prev + b)
        return r, inside, cam, uv

    def jacobian(self, cam: np.ndarray, uv: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """``[K, 7]`` derivatives by ``(w [3], v [3], b)`` of the residuals ``keep [M] bool``
        selects; ``cam`` and ``uv`` are already the selected rows of :meth:`project`."""
        row = self.row[keep]
        gx, gy = self._sample(self.gx, uv, row), self._sample(self.gy, uv, row)
        x, y, z = cam[:, 0], cam[:, 1], cam[:, 2]
        fx, fy = self.f
        # d I / d(camera point): image gradient times the projection's Jacobian
        dI = np.stack([gx * fx / z, gy * fy / z, -(gx * fx * x + gy * fy * y) / z**2], axis=1)
        # a left increment moves the point p = T X (before the view offset) by w x p + v
        p = cam + self.offset[keep]
        return np.concatenate([np.cross(p, dI), dI, -np.ones((len(p), 1))], axis=1)


def _robust_sigma(r: np.ndarray) -> float:
    """Scale of residuals ``[N]`` from their median absolute deviation (Gaussian-consistent)."""
    return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else float("inf")


def _solve_level(level: _Level, T: np.ndarray, b: float, config: DirectConfig) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt on one pyramid level from ``(T, b)``; returns the refined pair."""
    lam = 1e-3
    current = level.residuals(T, b)  # the accepted trial's evaluation is reused by the next iteration
    for _ in range(config.iterations):
        r, inside, cam, uv = current
        if inside.sum() < 20:
            break
        r = r[inside]
        k = config.huber_k * max(_robust_sigma(r), 0.5)
        weight = np.minimum(1.0, k / np.maximum(np.abs(r), 1e-12))
        J = level.jacobian(cam[inside], uv[inside], inside)
        Jw = J * weight[:, None]
        H, g = Jw.T @ J, Jw.T @ r
        cost = float(np.sum(weight * r**2)) / len(r)
        improved = False
        while lam < 1e6:
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
            T_new, b_new = _se3_exp(step[:6]) @ T, b + step[6]
            trial = level.residuals(T_new, b_new)
            r2, inside2 = trial[0], trial[1]
            if inside2.sum() >= 20:
                r2 = r2[inside2]
                w2 = np.minimum(1.0, k / np.maximum(np.abs(r2), 1e-12))
                if float(np.sum(w2 * r2**2)) / len(r2) < cost:
                    T, b, current, lam, improved = T_new, b_new, trial, max(lam / 10.0, 1e-7), True
                    break
            lam *= 10.0
        if not improved or np.linalg.norm(step[:6]) < 1e-7:
            break
    return T, b


def align_direct(
    prev_gray: np.ndarray,
    prev_disparity: np.ndarray,
    cur_gray: np.ndarray,
    calib: StereoCalibration,
    cur_right_gray: np.ndarray | None = None,
    prev_right_gray: np.ndarray | None = None,
    config: DirectConfig | None = None,
) -> DirectResult:
    """Photometric rigid motion ``T_cur_prev`` of the left camera between two frames.

    Args:
        prev_gray: ``[H, W]`` previous left image, grey levels (uint8 or float).
        prev_disparity: ``[H, W]`` float disparity of the previous left image, pixels, 0 = invalid.
        cur_gray: ``[H, W]`` current left image.
        calib: calibration of these images.
        cur_right_gray: ``[H, W]`` current right image, or None (left view only).
        prev_right_gray: ``[H, W]`` previous right image, or None. With it, the right camera's
            brightness relative to the left one is measured on the previous pair
            (:func:`stereo_photometry`) and undone in the current right image; without,
            the two cameras are taken to respond alike.
        config: options; :class:`DirectConfig` defaults when None.
    Returns:
        :class:`DirectResult`; ``ok=False`` with a one-line ``reason`` when the frames are
        narrower than ``config.min_width_px``, too few usable pixels remain or the alignment
        explains too little of the change.
    """
    cfg = config or DirectConfig()
    prev = np.asarray(prev_gray, dtype=np.float32)
    cur = np.asarray(cur_gray, dtype=np.float32)
    disp = np.where(np.isfinite(prev_disparity), prev_disparity, 0.0).astype(np.float32)
    if prev.ndim != 2 or cur.shape != prev.shape or disp.shape != prev.shape:
        raise ValueError(
            "align_direct: prev_gray, cur_gray and prev_disparity must share [H, W], got "
            f"{list(prev.shape)}, {list(cur.shape)} and {list(disp.shape)}"
        )
    if prev.shape[1] < cfg.min_width_px:
        return DirectResult(np.eye(4), 0, 0.0, float("nan"), float("nan"), float("nan"), False,
                            f"direct alignment: frames {prev.shape[1]} px wide are too small to align (need "
                            f"{cfg.min_width_px} px)")
    views = [cur]
    if cur_right_gray is not None:
        right = np.asarray(cur_right_gray, dtype=np.float32)
        if right.shape != prev.shape:
            raise ValueError(f"align_direct: cur_right_gray must be {list(prev.shape)}, got {list(right.shape)}")
        gain, bias = (1.0, 0.0) if prev_right_gray is None else stereo_photometry(prev, prev_right_gray, disp)
        views.append((right - bias) / gain)
    w = prev.shape[1]
    n_levels = max(1, int(np.floor(np.log2(max(w, 1) / cfg.coarsest_width_px))) + 1)
    prev_pyr = _pyramid(prev, n_levels)
    view_pyrs = [_pyramid(v, n_levels) for v in views]

    smooth = _smooth_disparity(disp)
    T = np.eye(4)
    b = 0.0
    level = None
    for l in reversed(range(n_levels)):
        xyz, i_prev = _lift_level(prev_pyr[l], disp, smooth, 2**l, calib, cfg)
        if len(xyz) < 20:
            continue
        level = _Level(xyz, i_prev, [p[l] for p in view_pyrs], 2**l, calib)
        T, b = _solve_level(level, T, b, cfg)

    identity = np.eye(4)

    def result(ok: bool, reason: str, n: int = 0, frac: float = 0.0, res: float = float("nan"),
               res0: float = float("nan"), motion: float = float("nan"), corr: float = float("nan")) -> DirectResult:
        return DirectResult(T if ok else identity, n, frac, res, res0, motion, ok, reason, corr)

    if level is None or len(level.xyz) == 0:
        return result(False, "direct alignment: too few high-gradient pixels with valid depth")
    r, inside, _, uv = level.residuals(T, b)
    n_in, frac = int(inside.sum()), float(inside.mean())
    if n_in < cfg.min_points or frac < cfg.min_in_view:
        return result(False, f"direct alignment: {n_in} pixels ({frac:.0%}) stay in view, need {cfg.min_points} and "
                      f"{cfg.min_in_view:.0%}", n_in, frac)
    r0, inside0, _, uv0 = level.residuals(identity, 0.0)
    res, res0 = float(np.mean(np.abs(r[inside]))), float(np.mean(np.abs(r0[inside0])))
    # the current images where the motion puts the points, against the previous image there
    seen, said = (r + level.i_prev + b)[inside], level.i_prev[inside]
    corr = float(np.corrcoef(seen, said)[0, 1]) if seen.std() > 0 and said.std() > 0 else 0.0
    both = inside & inside0
    motion = float(np.mean(np.linalg.norm(uv[both] - uv0[both], axis=1))) if both.any() else float("inf")
    if not np.all(np.isfinite(T)):
        return result(False, "direct alignment: non-finite solution", n_in, frac)
    if motion >= cfg.min_motion_px and res > cfg.max_residual_ratio * res0:
        return result(False, f"direct alignment explains too little: residual {res:.2f} vs {res0:.2f} grey levels "
                      "with no motion", n_in, frac, res, res0, motion, corr)
    if motion < cfg.min_motion_px and res > cfg.max_static_residual:
        return result(False, f"direct alignment: no motion explains the images (residual {res:.2f} grey levels "
                      f"with {motion:.2f} px of motion)", n_in, frac, res, res0, motion, corr)
    if corr < cfg.min_correlation:
        return result(False, f"direct alignment: the images do not correlate under its motion (ZNCC {corr:.2f} < "
                      f"{cfg.min_correlation:.2f}): not the same scene", n_in, frac, res, res0, motion, corr)
    return result(True, "", n_in, frac, res, res0, motion, corr)
