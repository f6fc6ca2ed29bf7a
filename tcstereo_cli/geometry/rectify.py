"""Rectify an unrectified stereo rig: what ``tcstereo run`` does with a ``cv2.stereoCalibrate`` file.

A :class:`StereoRig` is the two cameras as calibrated: intrinsics ``K1, K2``, distortion
``D1, D2``, the right camera's pose ``X_right = R X_left + T`` (OpenCV's convention) and
the lens model: ``pinhole`` (OpenCV's standard model, radial-tangential distortion) or
``fisheye`` (OpenCV's fisheye model, Kannala-Brandt's equidistant projection
``r = f theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``, Kalibr's
``equidistant``). :func:`rectify_rig` turns it into a :class:`Rectification`: both views
share ``fx, fy, cx, cy`` (``CALIB_ZERO_DISPARITY``: disparity 0 is at infinity) and hold
only pixels their camera saw (no black borders for the network to match), with per-view
remap tables. Its ``calibration`` is the :class:`StereoCalibration` of the rectified pair,
baseline ``|T|`` in the units of ``T``.

* ``pinhole``: ``cv2.stereoRectify`` with ``alpha = 0``.
* ``fisheye``: ``cv2.fisheye.stereoRectify`` for the rotations; a pinhole view cannot hold a
  fisheye's whole field of view, so the rectified views keep the raw cameras' focal length
  (the smaller ``fy``; enlarged only where the view would reach past the raw image) and put
  the left camera's optical axis at its raw principal point. The periphery is cut off.

The rectified left camera is the physical left camera turned by ``R1``:
``X_rect = R1 X_cam``. Disparity, depth and point clouds are in the rectified view;
poses are converted at the boundary (:meth:`Rectification.rectified_poses` for poses read
from a file, :meth:`Rectification.camera_poses` for estimated ones), so pose files always
describe the physical left camera.

A rig whose cameras look too far apart (turned by a wrong ``R``) leaves parts of the rectified
views outside what its cameras saw: black pixels, where no disparity can be found.
:meth:`Rectification.coverage` measures the share of each view inside its raw image; a rig
whose views hold almost none (under :data:`LEAST_COVERAGE`) is refused, and
:func:`coverage_warnings` says when a view is less than :data:`FULL_COVERAGE` covered (rigs
rectified as they should be are fully covered: ``alpha = 0`` and the fisheye projections keep
every rectified pixel inside both raw images).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration, scaled_intrinsics
from tcstereo_cli.geometry.pose import invert_pose, make_pose

__all__ = ["FULL_COVERAGE", "LEAST_COVERAGE", "LENS_MODELS", "Rectification", "StereoRig", "camera_poses",
           "coverage_warnings", "rectified_poses", "rectify_rig"]

#: the lens models a rig may have, and the numbers of distortion coefficients each takes
LENS_MODELS = {"pinhole": (0, 4, 5, 8, 12, 14), "fisheye": (4,)}

#: a rig whose rectified left or right view lies less than this share inside its raw image is refused
#: (a camera turned 90 deg: 0 %); a view less than :data:`FULL_COVERAGE` covered is warned about (cameras
#: turned 40 deg each way: 45 % and 50 %; every rig rectified as it should be, pinhole or fisheye: 100 %)
LEAST_COVERAGE = 0.10
FULL_COVERAGE = 0.90


@dataclass(frozen=True)
class StereoRig:
    """Two calibrated, unrectified cameras (``cv2.stereoCalibrate``'s result).

    Attributes:
        K1, K2: ``[3, 3]`` intrinsics of the left and right camera, pixels.
        D1, D2: distortion coefficients, OpenCV order: ``pinhole`` 0, 4, 5, 8, 12 or 14 of
            them (``k1 k2 p1 p2 [k3 ...]``), ``fisheye`` 4 (``k1 k2 k3 k4``).
        R, T: ``[3, 3]`` and ``[3]``: ``X_right = R X_left + T``; ``T`` in the rig's units
            (metres expected; the baseline and depth come out in these units).
        image_size: ``(width, height)`` the cameras were calibrated at, or None (then the
            frames' size is taken to be it).
        lens_model: ``pinhole`` or ``fisheye`` (see the module docstring).
    """

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int] | None = None
    lens_model: str = "pinhole"

    def __post_init__(self) -> None:
        if self.lens_model not in LENS_MODELS:
            raise InputError(f"stereo rig: lens model {self.lens_model!r} is not one of {', '.join(LENS_MODELS)}")
        lengths = LENS_MODELS[self.lens_model]
        shapes = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3)}
        for name in ("K1", "D1", "K2", "D2", "R", "T"):
            a = np.array(getattr(self, name), dtype=np.float64)  # a contiguous copy, as cv2.fisheye needs
            a = a.reshape(-1) if name in ("D1", "D2", "T") else a
            if name in shapes and a.shape != shapes[name]:
                raise InputError(f"stereo rig: {name} must be 3x3, got {'x'.join(map(str, a.shape))}")
            if name in ("D1", "D2") and a.size not in lengths:
                *more, last = (str(n) for n in lengths if n)
                counts = f"{', '.join(more)} or {last}" if more else last
                raise InputError(f"stereo rig: {name} of a {self.lens_model} lens must hold {counts} coefficients, got {a.size}")
            if name == "T" and a.size != 3:
                raise InputError(f"stereo rig: T must hold 3 numbers, got {a.size}")
            if not np.isfinite(a).all():
                raise InputError(f"stereo rig: {name} holds non-finite numbers")
            object.__setattr__(self, name, a)
        if not np.allclose(self.R @ self.R.T, np.eye(3), atol=1e-5) or np.linalg.det(self.R) < 0:
            raise InputError("stereo rig: R is not a rotation matrix")
        for name in ("K1", "K2"):
            K = getattr(self, name)
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise InputError(f"stereo rig: {name} has a non-positive focal length")
            if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
                raise InputError(f"stereo rig: {name}'s last row must be 0 0 1, got {K[2].tolist()} "
                                 "(is it transposed, as MATLAB's IntrinsicMatrix is?)")
        if np.linalg.norm(self.T) == 0:
            raise InputError("stereo rig: T is zero: no baseline")
        if self.image_size is not None:
            w, h = (int(v) for v in self.image_size)
            if w <= 0 or h <= 0:
                raise InputError(f"stereo rig: image size must be positive, got {w}x{h}")
            object.__setattr__(self, "image_size", (w, h))

    def scaled_to(self, size_hw: tuple[int, int]) -> "StereoRig":
        """The rig for frames of ``size_hw`` (``(H, W)``): the same rig when no calibration size is
        recorded or it matches; intrinsics scaled when the frames are a resized copy (same aspect
        ratio within 1 %), with pixel centres kept (``c' = (c + 0.5) s - 0.5``).

        Raises:
            InputError: the frames' aspect ratio differs from the calibration's.
        """
        h, w = size_hw
        if self.image_size is None or self.image_size == (w, h):
            return self
        cw, ch = self.image_size
        sx, sy = w / cw, h / ch
        if abs(sx / sy - 1.0) > 0.01:
            raise InputError(f"the stereo rig was calibrated at {cw}x{ch}, the frames are {w}x{h} (another aspect ratio)")
        K1, K2 = (scaled_intrinsics(K, sx, sy) for K in (self.K1, self.K2))
        return replace(self, K1=K1, K2=K2, image_size=(w, h))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (lists of numbers), e.g. for ``run.json``; :meth:`from_dict` reads it back."""
        out: dict[str, Any] = {k: getattr(self, k).tolist() for k in ("K1", "D1", "K2", "D2", "R", "T")}
        out["image_size"] = None if self.image_size is None else list(self.image_size)
        out["lens_model"] = self.lens_model
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "StereoRig":
        """The rig of :meth:`to_dict` (a record without ``lens_model`` is a pinhole rig)."""
        size = d.get("image_size")
        return cls(*(np.asarray(d[k], dtype=np.float64) for k in ("K1", "D1", "K2", "D2", "R", "T")),
                   image_size=None if size is None else (int(size[0]), int(size[1])),
                   lens_model=d.get("lens_model", "pinhole"))


@dataclass(frozen=True)
class Rectification:
    """A rig's rectification for frames of one size.

    Attributes:
        size_hw: ``(H, W)`` of the frames, raw and rectified.
        R1, R2: ``[3, 3]`` rotations from each physical camera to its rectified one.
        P1, P2: ``[3, 4]`` projections of the rectified views.
        calibration: the rectified pair's :class:`StereoCalibration`.
        maps: ``((left x, left y), (right x, right y))`` ``[H, W]`` float32 remap tables: the raw
            pixel each rectified pixel samples.
    """

    size_hw: tuple[int, int]
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    calibration: StereoCalibration
    maps: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
    _coverage: tuple[float, float] | None = field(default=None, init=False, repr=False, compare=False)

    def remap(self, image: np.ndarray, view: str) -> np.ndarray:
        """The rectified ``[H, W(, C)]`` image of a raw frame of the ``left`` or ``right`` camera
        (bilinear; pixels seen by no raw pixel are 0, which ``alpha = 0`` keeps out of view)."""
        mx, my = self.maps[0 if view == "left" else 1]
        if np.shape(image)[:2] != self.size_hw:
            raise InputError(f"rectification: frame is {list(np.shape(image)[:2])}, expected {list(self.size_hw)}")
        return cv2.remap(np.ascontiguousarray(image), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    def coverage(self) -> tuple[float, float]:
        """``(left, right)``: the share (0 to 1) of each rectified view's ``[H, W]`` pixels whose remap
        table lands inside its raw image (``-0.5 <= x <= W - 0.5``, the same for ``y``); the others
        sample nothing and are black. Measured once (full-size masks of both tables), at the first
        call (:func:`rectify_rig` makes it), and kept: the tables are not to change."""
        if self._coverage is None:
            h, w = self.size_hw
            shares = tuple(float(np.mean((mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5)))
                           for mx, my in self.maps)
            object.__setattr__(self, "_coverage", shares)  # frozen: set once, as a cache
        assert self._coverage is not None
        return self._coverage

    def rectified_poses(self, T_world_cam: np.ndarray) -> np.ndarray:
        """:func:`rectified_poses` with this rectification's ``R1``."""
        return rectified_poses(T_world_cam, self.R1)

    def camera_poses(self, T_world_rect: np.ndarray) -> np.ndarray:
        """:func:`camera_poses` with this rectification's ``R1``."""
        return camera_poses(T_world_rect, self.R1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for ``run.json``: ``R1``, ``R2``, and ``P1``, ``P2`` in the pixels of the
        frames as read (:attr:`size_hw`), before ``--scale``; the calibration a run records is that of
        the processed frames."""
        return {"R1": self.R1.tolist(), "R2": self.R2.tolist(), "P1": self.P1.tolist(), "P2": self.P2.tolist()}


def rectified_poses(T_world_cam: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """``[N, 4, 4]`` poses of the rectified left camera from those of the physical one (same world);
    ``R1`` ``[3, 3]`` turns the physical camera into the rectified one (``X_rect = R1 X_cam``)."""
    return np.asarray(T_world_cam, dtype=np.float64) @ invert_pose(make_pose(R1, np.zeros(3)))


def camera_poses(T_world_rect: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """``[N, 4, 4]`` poses of the physical left camera from a trajectory of the rectified one whose
    world frame is a rectified camera (the first frame's, for estimated poses); the world frame
    becomes the corresponding physical camera."""
    S = make_pose(R1, np.zeros(3))
    return invert_pose(S) @ np.asarray(T_world_rect, dtype=np.float64) @ S


def rectify_rig(rig: StereoRig, size_hw: tuple[int, int]) -> Rectification:
    """Rectify ``rig`` for frames of ``size_hw`` (``(H, W)``); see the module docstring.

    Raises:
        InputError: the frames' aspect ratio differs from the calibration's, the right camera
            is not to the right of the left one (views swapped, or a vertical rig), or the
            rectification leaves no common view (a rectified view less than :data:`LEAST_COVERAGE`
            inside its raw image, :meth:`Rectification.coverage`).
    """
    h, w = size_hw
    rig = rig.scaled_to(size_hw)
    if rig.lens_model == "fisheye":
        R1, R2, _P1, _P2, _Q = cv2.fisheye.stereoRectify(
            rig.K1, rig.D1, rig.K2, rig.D2, (w, h), rig.R, rig.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY
        )
        P1, P2 = _fisheye_projections(rig, R1, R2, size_hw)
    else:
        D1, D2 = (None if D.size == 0 else D for D in (rig.D1, rig.D2))
        R1, R2, P1, P2, _Q, _roi1, _roi2 = cv2.stereoRectify(
            rig.K1, D1, rig.K2, D2, (w, h), rig.R, rig.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0
        )
    if abs(P2[1, 3]) > abs(P2[0, 3]):
        raise InputError("the stereo rig is vertical (T is mostly along y); tcstereo needs a left-right rig")
    fx = float(P1[0, 0])
    baseline = -float(P2[0, 3]) / float(P2[0, 0])
    if baseline <= 0:
        raise InputError(
            f"the stereo rig's right camera is to the left of the left one (T = {rig.T.round(4).tolist()}, whose x "
            "is minus the baseline for a left-right rig: X_right = R X_left + T, as cv2.stereoCalibrate gives them): "
            "is T's sign flipped, are R and T the other way round (the left camera's pose in the right one's, as an "
            "inverted Kalibr T_cn_cnm1), or are the cameras swapped in the file? Giving LEFT and RIGHT the other way "
            "round does not change which camera the file calls the left one"
        )
    if not (np.isfinite(P1).all() and fx > 0):
        raise InputError("the stereo rig cannot be rectified (no common view)")
    calib = StereoCalibration(fx=fx, fy=float(P1[1, 1]), cx=float(P1[0, 2]), cy=float(P1[1, 2]), baseline_m=baseline)
    maps = tuple(_remap_tables(rig, K, D, Rr, P, size_hw)
                 for K, D, Rr, P in ((rig.K1, rig.D1, R1, P1), (rig.K2, rig.D2, R2, P2)))
    rect = Rectification((h, w), R1, R2, P1, P2, calib, maps)  # type: ignore[arg-type]
    if min(rect.coverage()) < LEAST_COVERAGE:
        raise InputError(f"the stereo rig cannot be rectified (no common view): {_coverage_text(rect)}; are R and T "
                         "the right camera's pose in the left camera's frame?")
    return rect


def coverage_warnings(rect: Rectification) -> list[str]:
    """What to say about a rectification whose left or right view lies less than :data:`FULL_COVERAGE`
    inside its raw image (:meth:`Rectification.coverage`); empty when both are covered."""
    if min(rect.coverage()) >= FULL_COVERAGE:
        return []
    return [f"{_coverage_text(rect)}; the rest of each view is black, where no disparity is found (cameras "
            "turned far from each other: are R and T the rig's?)"]


def _coverage_text(rect: Rectification) -> str:
    """The shares of :meth:`Rectification.coverage` in words, e.g. ``"45.2 % of the rectified left view
    and 49.5 % of the right one lie inside the cameras' images"``."""
    left, right = rect.coverage()
    return (f"{100 * left:.1f} % of the rectified left view and {100 * right:.1f} % of the right one lie inside "
            "the cameras' images")


def _remap_tables(rig: StereoRig, K: np.ndarray, D: np.ndarray, R_rect: np.ndarray, P: np.ndarray,
                  size_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` ``[H, W]`` float32: the raw pixel of one camera that each rectified pixel samples."""
    h, w = size_hw
    if rig.lens_model == "fisheye":
        return cv2.fisheye.initUndistortRectifyMap(K, D, R_rect, P[:, :3], (w, h), cv2.CV_32FC1)
    return cv2.initUndistortRectifyMap(K, None if D.size == 0 else D, R_rect, P[:, :3], (w, h), cv2.CV_32FC1)


def _fisheye_projections(rig: StereoRig, R1: np.ndarray, R2: np.ndarray,
                         size_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``[3, 4]`` projections ``P1, P2`` of a fisheye rig's rectified views (rotations ``R1, R2``).

    Focal length ``f``: the smaller raw ``fy``, so the centre keeps its resolution; the left
    camera's optical axis lands on its raw principal point (``c = c_raw - f a_xy / a_z`` with
    ``a = R1 (0, 0, 1)``). Where a view's border would then sample outside its raw image (weak
    lenses), ``f`` grows until it does not. ``P2 = K [I | R2 T]``.
    """
    h, w = size_hw
    axis = R1[:, 2]
    border = np.concatenate([
        np.stack([np.arange(w, dtype=np.float64), np.zeros(w)], 1),
        np.stack([np.arange(w, dtype=np.float64), np.full(w, h - 1.0)], 1),
        np.stack([np.zeros(h), np.arange(h, dtype=np.float64)], 1),
        np.stack([np.full(h, w - 1.0), np.arange(h, dtype=np.float64)], 1),
    ])

    def intrinsics(f: float) -> np.ndarray:
        c = rig.K1[:2, 2] - f * axis[:2] / axis[2]
        return np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])

    def inside(f: float) -> bool:
        K_new = intrinsics(f)
        rays = np.linalg.inv(K_new) @ np.concatenate([border, np.ones((len(border), 1))], 1).T  # [3, M]
        for K, D, R_rect in ((rig.K1, rig.D1, R1), (rig.K2, rig.D2, R2)):
            X = R_rect.T @ rays  # rectified rays in the raw camera
            if (X[2] <= 0).any():
                return False
            raw, _ = cv2.fisheye.projectPoints(X.T.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
            raw = raw.reshape(-1, 2)
            if not ((raw >= -0.5).all() and (raw[:, 0] <= w - 0.5).all() and (raw[:, 1] <= h - 0.5).all()):
                return False
        return True

    f = float(min(rig.K1[1, 1], rig.K2[1, 1]))
    if not inside(f):
        lo, hi = f, 2.0 * f
        while not inside(hi):
            lo, hi = hi, 2.0 * hi
            if hi > 1e3 * f:
                raise InputError("the stereo rig cannot be rectified (no common view)")
        for _ in range(40):  # bisection to well under a thousandth of a pixel of focal length
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if inside(mid) else (mid, hi)
        f = hi
    K_new = intrinsics(f)
    P1 = np.concatenate([K_new, np.zeros((3, 1))], 1)
    P2 = np.concatenate([K_new, (K_new @ (R2 @ rig.T)).reshape(3, 1)], 1)
    return P1, P2
