"""Resizing frames and disparity maps, consistently with :meth:`StereoCalibration.scaled`.

Sizes are ``(H, W)``. A resize by ``(sx, sy) = (W' / W, H' / H)`` maps pixel ``x`` to
``(x + 0.5) * sx - 0.5`` (pixel centres at integer coordinates), which is what
``cv2.resize`` does and what ``StereoCalibration.scaled(sx, sy)`` assumes. Disparity is a
horizontal length in pixels, so resizing a disparity map also multiplies it by ``sx``.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["FRAME_SIDE_PX", "resize_disparity", "resize_image", "scaled_size"]

#: Processed frames: at least (width, height), at most this many pixels a side (8K video is
#: 7680 wide). Narrower frames leave no disparity range (SGBM searches 16 px at the least).
FRAME_SIDE_PX = ((32, 16), 8192)


def scaled_size(size_hw: tuple[int, int], scale: float) -> tuple[int, int]:
    """``(H, W)`` times ``scale``, rounded, at least 1 pixel each."""
    h, w = size_hw
    return max(1, int(round(h * scale))), max(1, int(round(w * scale)))


def _interpolation(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> int:
    """Area averaging to shrink (no aliasing), bilinear to enlarge."""
    return cv2.INTER_AREA if dst_hw[0] * dst_hw[1] < src_hw[0] * src_hw[1] else cv2.INTER_LINEAR


def resize_image(img: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """``[H, W]`` or ``[H, W, C]`` image resized to ``size_hw`` (returned as is when it has that size)."""
    h, w = size_hw
    if img.shape[:2] == (h, w):
        return img
    return cv2.resize(img, (w, h), interpolation=_interpolation(img.shape[:2], size_hw))


def resize_disparity(disp: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """``[H, W]`` float disparity (pixels) resized to ``size_hw`` and rescaled to its pixels
    (times ``W' / W``)."""
    if disp.ndim != 2:
        raise ValueError(f"disparity must be [H, W], got {list(disp.shape)}")
    if disp.shape == tuple(size_hw):
        return disp
    sx = size_hw[1] / disp.shape[1]
    return (resize_image(disp, size_hw) * sx).astype(disp.dtype, copy=False)
