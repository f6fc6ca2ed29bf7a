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

__all__ = [
    "BASELINE_RANGE_M", "MAX_PIXELS", "StereoCalibration", "depth_from_disparity", "disparity_from_depth", "project",
    "scaled_intrinsics", "unproject",
]

#: The largest focal length and principal point offset, pixels, of any camera, with a wide margin
#: (a 100-megapixel sensor behind a 2 m telephoto lens has a focal length of about 500,000 px).
MAX_PIXELS = 1e7
#: The shortest and the longest stereo baseline, metres, of any rig, with a wide margin: a thousand
#: times beyond the baselines :mod:`tcstereo_cli.calibration_fit` warns about as given in the wrong
#: unit (millimetres read as metres, and the other way round), which stay accepted.
BASELINE_RANGE_M = (1e-6, 1e5)
#: The largest depth or disparity a float32 map holds.
_FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class StereoCalibration:
    """Intrinsics of the rectified left camera and the stereo baseline.

    Attributes:
        fx, fy: focal lengths in pixels (> 0, at most :data:`MAX_PIXELS`).
        cx, cy: principal point in pixels (pixel-centre convention above; within :data:`MAX_PIXELS`
            of the origin).
        baseline_m: distance between the two optical centres, metres (within :data:`BASELINE_RANGE_M`).

    Raises:
        InputError: a value that is not a finite number, a focal length or baseline that is not
            positive, a value beyond any camera (the bounds above; such a file is not a camera's
            calibration, and depth would overflow).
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
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if abs(value) > MAX_PIXELS:
                raise InputError(f"calibration: {name} {value:g} px is beyond any camera (at most {MAX_PIXELS:g} px "
                                 "in magnitude); is the calibration in other units?")
        shortest, longest = BASELINE_RANGE_M
        if not shortest <= self.baseline_m <= longest:
            raise InputError(f"calibration: baseline {self.baseline_m:g} m is beyond any stereo rig ({shortest:g} to "
                             f"{longest:g} m); is the calibration in other units?")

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


def _reciprocal_map(values: np.ndarray, fb: float) -> np.ndarray:
    """``fb / values`` as float32, 0 where ``values`` is invalid: not finite, ``<= 0``, or so small
    that the quotient is beyond float32 (a disparity of 1e-40 px is no depth a map can hold), so
    that nothing overflows (no ``inf``, no numpy overflow warning)."""
    v = np.asarray(values, dtype=np.float64)
    valid = np.isfinite(v) & (v > 0) & (v >= fb / _FLOAT32_MAX)
    out = np.zeros_like(v)
    out[valid] = fb / v[valid]
    return out.astype(np.float32)


def depth_from_disparity(disparity: np.ndarray, calib: StereoCalibration) -> np.ndarray:
    """Depth in metres from disparity in pixels; invalid (``<= 0``, non-finite, or a depth beyond
    float32) -> 0.

    Args:
        disparity: ``[H, W]`` float, pixels.
    Returns:
        ``[H, W]`` float32 depth, metres, 0 where the disparity is invalid.
    """
    return _reciprocal_map(disparity, calib.fx * calib.baseline_m)


def disparity_from_depth(depth: np.ndarray, calib: StereoCalibration) -> np.ndarray:
    """Disparity in pixels from depth in metres; invalid (``<= 0``, non-finite, or a disparity
    beyond float32) -> 0."""
    return _reciprocal_map(depth, calib.fx * calib.baseline_m)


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
