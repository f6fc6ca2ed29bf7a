"""Pinhole stereo camera: intrinsics, baseline, depth <-> disparity, (un)projection.

Conventions, stated once for the whole project:

* Pixel coordinates ``(x, y)``: ``x`` to the right, ``y`` down, the *centre* of
  the top-left pixel is ``(0, 0)``.
* Camera frame: ``x`` right, ``y`` down, ``z`` forward (optical axis), metres.
* Disparity ``d`` is positive, in pixels of the left image: a left pixel at
  ``x`` sees the same point as the right pixel at ``x - d``.
  ``depth = fx * baseline / d``. In files and arrays ``0`` means invalid.
* The rig is rectified: both views share ``fx, fy, cx, cy``; the right camera
  sits ``baseline_m`` metres along the left camera's ``+x`` axis.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass

import numpy as np

from tcstereo_cli.errors import InputError


@dataclass(frozen=True)
class StereoCalibration:
    """Intrinsics of the rectified left camera and the stereo baseline.

    Attributes:
        fx, fy: focal lengths in pixels (> 0).
        cx, cy: principal point in pixels (pixel-centre convention above).
        baseline_m: distance between the two optical centres, metres (> 0).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy", "baseline_m"):
            value = getattr(self, name)
            # numbers.Real also admits numpy scalars (np.float32 is no subclass of float); bool is no number here.
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
                raise InputError(f"calibration: {name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(f"calibration: focal length must be positive, got fx={self.fx}, fy={self.fy}")
        if self.baseline_m <= 0:
            raise InputError(f"calibration: baseline must be positive (metres), got {self.baseline_m}")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsic matrix, float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, sx: float, sy: float | None = None) -> "StereoCalibration":
        """Calibration of the images resized by ``sx`` (and ``sy``, default ``sx``).

        With pixel centres at integer coordinates a resize maps ``x`` to
        ``(x + 0.5) * s - 0.5``, so the principal point moves the same way.
        The baseline is unchanged.
        """
        K = scaled_intrinsics(self.K, sx, sx if sy is None else sy)
        return StereoCalibration(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], baseline_m=self.baseline_m)

    def shifted(self, dx: float, dy: float) -> "StereoCalibration":
        """Calibration after cropping/padding that moves the image origin by ``(-dx, -dy)``:
        the principal point becomes ``(cx + dx, cy + dy)`` (e.g. ``dx`` = left padding)."""
        return StereoCalibration(self.fx, self.fy, self.cx + dx, self.cy + dy, self.baseline_m)

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


def scaled_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """``[3, 3]`` intrinsics of images resized by ``sx`` and ``sy``: focal lengths (and skew) scale,
    and with pixel centres at integer coordinates ``x`` maps to ``(x + 0.5) * s - 0.5``, so the
    principal point moves the same way."""
    out = np.array(K, dtype=np.float64)
    out[0, 0], out[0, 1], out[0, 2] = K[0, 0] * sx, K[0, 1] * sx, (K[0, 2] + 0.5) * sx - 0.5
    out[1, 1], out[1, 2] = K[1, 1] * sy, (K[1, 2] + 0.5) * sy - 0.5
    return out


def depth_from_disparity(disparity: np.ndarray, calib: StereoCalibration) -> np.ndarray:
    """Depth in metres from disparity in pixels; invalid (``<= 0`` or non-finite) -> 0.

    Args:
        disparity: ``[H, W]`` float, pixels.
    Returns:
        ``[H, W]`` float32 depth, metres, 0 where the disparity is invalid.
    """
    d = np.asarray(disparity, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    depth = np.zeros_like(d)
    depth[valid] = calib.fx * calib.baseline_m / d[valid]
    return depth.astype(np.float32)


def disparity_from_depth(depth: np.ndarray, calib: StereoCalibration) -> np.ndarray:
    """Disparity in pixels from depth in metres; invalid (``<= 0`` or non-finite) -> 0."""
    z = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(z) & (z > 0)
    disp = np.zeros_like(z)
    disp[valid] = calib.fx * calib.baseline_m / z[valid]
    return disp.astype(np.float32)


def unproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """3-D points in the camera frame for every pixel.

    Args:
        depth: ``[H, W]`` metres.
        K: ``[3, 3]`` intrinsics.
    Returns:
        ``[H, W, 3]`` float64 points ``z * K^-1 [x, y, 1]``.
    """
    h, w = depth.shape
    x, y = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = np.asarray(depth, dtype=np.float64)
    X = (x - K[0, 2]) / K[0, 0] * z
    Y = (y - K[1, 2]) / K[1, 1] * z
    return np.stack([X, Y, z], axis=-1)


def project(points: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates of camera-frame points.

    Args:
        points: ``[..., 3]`` camera-frame points, metres.
        K: ``[3, 3]`` intrinsics.
    Returns:
        ``(xy [..., 2], z [...])``; ``xy`` is NaN where ``z <= 0``.
    """
    p = np.asarray(points, dtype=np.float64)
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = K[0, 0] * p[..., 0] / z + K[0, 2]
        y = K[1, 1] * p[..., 1] / z + K[1, 2]
    xy = np.stack([x, y], axis=-1)
    xy[z <= 0] = np.nan
    return xy, z
