"""``--method sgbm``: OpenCV semi-global block matching as a :class:`StereoMethod`.

Defaults follow the usual OpenCV recipe for colour images (:func:`matcher_parameters` holds them):

* ``numDisparities`` = ``max_disp`` rounded up to a multiple of 16 (OpenCV's
  requirement), ``minDisparity`` = 0;
* ``blockSize`` = 5, smoothness penalties ``P1 = 8 * 3 * blockSize**2`` and
  ``P2 = 32 * 3 * blockSize**2`` (3 = colour channels);
* ``MODE_SGBM_3WAY`` (the fast 3-direction variant);
* ``uniquenessRatio`` 10, ``speckleWindowSize`` 100 with ``speckleRange`` 2,
  ``disp12MaxDiff`` 1 (left-right check), ``preFilterCap`` 63.

OpenCV returns fixed-point disparities (x16) with ``(minDisparity - 1) * 16``
for pixels without a match; they become float32 pixels with ``0`` = invalid.
The band of ``numDisparities`` columns at the left border, whose matches would
fall outside the right image, has no disparity. ``fill=True`` fills every
invalid pixel from its row neighbours (see :func:`fill_invalid_rows`).
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.methods.registry import MethodOutput, check_option, check_step_inputs, default_max_disp

__all__ = ["DEFAULT_MAX_DISP", "MAX_BLOCK_SIZE", "MIN_DISPARITIES", "SGBMMethod", "check_block_size", "create",
           "fill_invalid_rows", "matcher_parameters", "num_disparities_for"]

#: the largest disparity searched without ``max_disp``, pixels of the images matched: the default that the
#: registration of ``sgbm`` declares (:func:`~tcstereo_cli.methods.registry.default_max_disp`)
DEFAULT_MAX_DISP: float = float(default_max_disp("sgbm"))  # type: ignore[arg-type]


#: the fewest disparities OpenCV's SGBM searches (``numDisparities`` is a positive multiple of 16)
MIN_DISPARITIES = 16


def num_disparities_for(max_disp: float, width: int) -> int:
    """OpenCV's ``numDisparities``: ``max_disp`` rounded up to a multiple of 16,
    capped at the largest multiple of 16 below the image width (at least
    :data:`MIN_DISPARITIES`)."""
    n = max(MIN_DISPARITIES, int(math.ceil(max_disp / 16.0)) * 16)
    cap = max(MIN_DISPARITIES, ((width - 1) // 16) * 16)
    return min(n, cap)


def fill_invalid_rows(disparity: np.ndarray) -> np.ndarray:
    """Fill invalid pixels (``<= 0``) along each row from the background side.

    Each invalid pixel takes the smaller disparity (the farther surface) of the
    nearest valid pixels to its left and to its right in the same row; where
    only one side has a valid pixel (image borders), that one is used. Rows
    without any valid pixel stay 0. This is the row interpolation used for
    KITTI-style evaluation of sparse results: holes are mostly occlusions, and
    occluded pixels belong to the background.

    Args:
        disparity: ``[H, W]`` float disparity, pixels, ``<= 0`` = invalid.
    Returns:
        ``[H, W]`` float32, filled.
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"fill_invalid_rows: expected [H, W], got {list(d.shape)}")
    h, w = d.shape
    valid = d > 0
    cols = np.broadcast_to(np.arange(w), (h, w))
    # index of the nearest valid pixel at or left of x (-1: none), and at or right of x (w: none)
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(h)[:, None]
    padded = np.concatenate([d, np.zeros((h, 1), np.float32)], axis=1)  # column w reads as 0
    left_val = np.where(left_idx >= 0, padded[rows, np.clip(left_idx, 0, w)], np.inf)
    right_val = np.where(right_idx < w, padded[rows, right_idx], np.inf)
    fill = np.minimum(left_val, right_val)
    fill[~np.isfinite(fill)] = 0.0
    return np.where(valid, d, fill).astype(np.float32)


#: the largest ``block_size`` (``--block-size``): OpenCV's SGBM keeps its costs in 16 bits (``CostType`` is
#: ``short``) and starts every one at ``P2 = 32 * 3 * block**2``; from 19 (P2 34,656, above 32,767)
#: P2 wraps round and no pixel finds a match (every map empty, with OpenCV 5.1), at 17 it is 27,744.
#: OpenCV's documentation has the block odd and "normally" 3 to 11. 17 is also within the smallest
#: frames a run takes (16 px high: OpenCV repeats the border rows), so no block is wider than a frame.
MAX_BLOCK_SIZE = 17


def check_block_size(block_size: int, who: str) -> None:
    """Refuse a ``block_size`` (a whole number) that OpenCV's SGBM cannot match with: an even one (the
    window is centred on a pixel) or one outside 1 to :data:`MAX_BLOCK_SIZE`. ``who`` names the block in
    the message (``"SGBMMethod: block_size"``; ``"--block-size"``, whose check strips it as click names it).

    Raises:
        InputError: ``"SGBMMethod: block_size must be odd, 1 to 17 (OpenCV's 16-bit costs overflow above),
            got 4"``.
    """
    if not 1 <= block_size <= MAX_BLOCK_SIZE or block_size % 2 == 0:
        raise InputError(f"{who} must be odd, 1 to {MAX_BLOCK_SIZE} (OpenCV's 16-bit costs overflow above), "
                         f"got {block_size}")


def matcher_parameters(block_size: int) -> tuple[tuple[str, str | None, int | str], ...]:
    """The one table of OpenCV's ``StereoSGBM_create`` parameters but ``numDisparities`` (which follows
    the frames' width, :func:`num_disparities_for`), for blocks of ``block_size``: rows of ``(OpenCV
    keyword, the name SGBMMethod.describe records it under, value)``, ``mode`` by its name
    (``"SGBM_3WAY"`` is ``cv2.STEREO_SGBM_MODE_SGBM_3WAY``). The matcher is made with every row and the
    description (run.json's, which ``--resume`` compares) records every named one, in this order;
    ``minDisparity`` and ``preFilterCap`` are named None: runs have never recorded them, and recording
    them now would refuse the ``--resume`` of every earlier run."""
    bs = block_size
    return (
        ("blockSize", "block_size", bs),
        ("P1", "P1", 8 * 3 * bs * bs),
        ("P2", "P2", 32 * 3 * bs * bs),
        ("mode", "mode", "SGBM_3WAY"),
        ("uniquenessRatio", "uniqueness_ratio", 10),
        ("speckleWindowSize", "speckle_window", 100),
        ("speckleRange", "speckle_range", 2),
        ("disp12MaxDiff", "disp12_max_diff", 1),
        ("minDisparity", None, 0),
        ("preFilterCap", None, 63),
    )


def _check_options(who: str, max_disp: Any, block_size: Any, fill: Any) -> None:
    """Refuse an option of the wrong type (:func:`~tcstereo_cli.methods.registry.check_option`), named by
    ``who``: 5.5 became block 5, ``"false"`` a fill, inf an OverflowError."""
    for name, value, kind in (("max_disp", max_disp, "positive"), ("block_size", block_size, "count"),
                              ("fill", fill, "flag")):
        check_option(who, name, value, kind)


class SGBMMethod:
    """OpenCV StereoSGBM, one frame at a time (no temporal state).

    Args:
        max_disp: largest disparity searched, pixels of the images given to
            :meth:`step` (rounded up to a multiple of 16; capped below the width); None: 128.
        block_size: matching block size (a whole number, odd, 1 to :data:`MAX_BLOCK_SIZE`); None: 5.
        fill: fill invalid pixels with :func:`fill_invalid_rows` (True or False).

    Raises:
        InputError: an option of the wrong type or value, one line naming it
            (``"SGBMMethod: block_size must be a whole number >= 1, got 5.5"``).
    """

    name = "sgbm"
    temporal = False

    def __init__(self, max_disp: float | None = DEFAULT_MAX_DISP, block_size: int | None = 5,
                 fill: bool = False) -> None:
        _check_options("SGBMMethod", max_disp, block_size, fill)
        block_size = 5 if block_size is None else int(block_size)
        check_block_size(block_size, "SGBMMethod: block_size")
        self.max_disp = DEFAULT_MAX_DISP if max_disp is None else float(max_disp)
        self.block_size = block_size
        self.fill = bool(fill)
        # OpenCV's matcher keeps its work buffers: one per thread, so that threads sharing this
        # method (as streams may) do not overwrite each other's (wrong maps, silently)
        self._local = threading.local()

    def _matcher(self, num_disparities: int) -> Any:
        import cv2  # here, not at import: the commands read this module's limits, and start without OpenCV

        matchers: dict[int, Any] = self._local.__dict__.setdefault("matchers", {})
        m = matchers.get(num_disparities)
        if m is None:
            params = {keyword: value for keyword, _, value in matcher_parameters(self.block_size)}
            params["mode"] = getattr(cv2, f"STEREO_SGBM_MODE_{params['mode']}")
            m = cv2.StereoSGBM_create(numDisparities=num_disparities, **params)
            matchers[num_disparities] = m
        return m

    def init_state(self) -> None:
        return None

    def search_warnings(self, size_hw: tuple[int, int], asked: str | None = None) -> list[str]:
        """What to say before frames of ``size_hw`` ``(H, W)`` are matched when the disparities
        searched (:func:`num_disparities_for`) are not 0 to ``max_disp``: OpenCV searches a multiple
        of :data:`MIN_DISPARITIES`, and fewer than the frames are wide; the band of that many
        columns at the left border gets no disparity. ``asked`` names where ``max_disp`` came from
        (``"--max-disp 100"``); when the search is the one asked for, a warning only when that band
        is most of the frame (the default 128 on 160 px wide frames left 19 % of the pixels valid)."""
        w = size_hw[1]
        n = num_disparities_for(self.max_disp, w)
        asked = asked or "max_disp"
        if n == self.max_disp:
            return [] if 2 * n <= w else [
                f"sgbm gives no disparity to the {n} columns at the left border of the {w} px wide frames (a pixel "
                f"there has no match for every disparity 0 to {n - 1} px of {asked}), leaving {w - n} to match: a "
                f"smaller --max-disp, if the scene allows it, leaves more"]
        if n > self.max_disp:
            why = f"OpenCV's SGBM searches a multiple of {MIN_DISPARITIES} disparities, at least {MIN_DISPARITIES}"
        else:
            why = f"it searches fewer disparities than the {w} px wide frames have columns"
        if 2 * n > w:  # most of the frame is in the band without a disparity
            why += f"; the {n} columns at their left border get no disparity, leaving {w - n} to match"
        return [f"sgbm searches disparities 0 to {n - 1} px on the {w}x{size_hw[0]} frames, not the "
                f"{self.max_disp:g} px of {asked}: {why}"]

    def step(
        self,
        left: np.ndarray,
        right: np.ndarray,
        state: None,
        calib: StereoCalibration | None = None,
        T_world_cam: np.ndarray | None = None,
    ) -> tuple[MethodOutput, None]:
        """Disparity of one rectified pair.

        Args:
            left, right: ``[H, W, 3]`` uint8 RGB, same size, wider than :data:`MIN_DISPARITIES`.
            state, calib, T_world_cam: unused (SGBM is per frame), but checked as ``tcstereo`` checks
                them (:func:`~tcstereo_cli.methods.registry.check_step_inputs`), so that a caller's code
                behaves the same with either method: ``state`` None (what :meth:`init_state` and
                ``step`` return), ``calib`` a :class:`StereoCalibration` or None, ``T_world_cam`` a
                ``[4, 4]`` rigid motion or None, and a pose only with a calibration.
        Returns:
            ``(MethodOutput(disparity [H, W] float32, info), None)``; info holds
            ``valid_fraction`` (the fraction of pixels with a match, before filling) and
            ``num_disparities`` (the disparities searched, :func:`num_disparities_for`).
        Raises:
            InputError: images :func:`~tcstereo_cli.methods.registry.check_stereo_images` refuses, or
                too narrow ones; a state, calibration or pose
                :func:`~tcstereo_cli.methods.registry.check_step_inputs` refuses
                (``"SGBMMethod.step: T_world_cam must be [4, 4], got [3, 4]"``).
        """
        check_step_inputs(left, right, state, calib, T_world_cam, "SGBMMethod.step")
        if left.shape[1] <= MIN_DISPARITIES:  # OpenCV asserts, or crashes the process, on narrower ones
            raise InputError(f"SGBMMethod.step: images must be wider than {MIN_DISPARITIES} px, got {left.shape[1]}")
        n = num_disparities_for(self.max_disp, left.shape[1])
        raw = self._matcher(n).compute(np.ascontiguousarray(left), np.ascontiguousarray(right))
        disp = raw.astype(np.float32) / 16.0
        disp[raw <= 0] = 0.0  # (minDisparity - 1) * 16 = -16 marks "no match"; 0 is invalid by convention
        valid_fraction = float(np.count_nonzero(disp)) / disp.size
        if self.fill:
            disp = fill_invalid_rows(disp)
        info = {"valid_fraction": round(valid_fraction, 6), "num_disparities": n}
        return MethodOutput(disparity=disp, info=info), None

    def describe(self) -> dict[str, Any]:
        """What run.json records of this method (and ``--resume`` compares): its name, OpenCV's version,
        ``max_disp``, the named rows of :func:`matcher_parameters` and ``fill``."""
        import cv2

        recorded = {name: value for _, name, value in matcher_parameters(self.block_size) if name is not None}
        return {"name": self.name, "opencv": cv2.__version__, "max_disp": self.max_disp, **recorded, "fill": self.fill}


def create(max_disp: float | None = None, block_size: int | None = None, fill: bool = False) -> SGBMMethod:
    """Registry factory: ``None`` options take the defaults (128 px, block 5).

    Raises:
        InputError: an option of the wrong type (named by the registry's name, ``"sgbm: max_disp must
            be a number > 0, got '64'"``) or value (:class:`SGBMMethod`'s checks: an even block).
    """
    _check_options("sgbm", max_disp, block_size, fill)
    return SGBMMethod(max_disp=max_disp, block_size=block_size, fill=fill)
