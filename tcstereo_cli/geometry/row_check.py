"""Do the two views' rows line up? A check of the first frame a run processes.

Every method matches a left pixel along the same row of the right view, so a pair whose rows do
not line up (a calibration of other cameras or of another frame size, ``R`` transposed, ``K1``
and ``K2`` swapped) or whose views are swapped gives wrong disparities without any error. Both
show in a few features matched between the views (as the method sees them: rectified, resized):

* the median vertical offset ``|y_right - y_left|`` of the matches is about 0.1-0.3 px for a
  pair rectified as it should be (measured on rigs rendered with known geometry, pinhole and
  fisheye, and on rectified synthetic sequences) and several pixels for a wrong calibration (``K1``/``K2``
  swapped 4 px, ``R`` transposed 21 px, raw views swapped 25 px): above :data:`ROW_OFFSET_PX`
  the rows are said not to line up;
* in a pair whose rows line up, the disparity ``x_left - x_right`` of a match is never clearly
  negative, except for a mismatch (0-3 % of the matches measured); in a swapped pair nearly all
  of them are (98-100 %): above :data:`SWAPPED_SHARE` the views are said to look swapped. (So are
  those of a rig whose ``R`` turns the rectified views the wrong way: ``R`` transposed for a rig
  whose cameras are turned in yaw.)

Features: ORB corners and descriptors (any disparity, any vertical offset), pairs kept when the
best match is clearly better than the second (Lowe's ratio), each refined to sub-pixel by
Lucas-Kanade and kept when tracking it back lands on its left corner. With fewer than
:data:`MIN_MATCHES` matches (a textureless frame, small frames) nothing is said, except that views
whose rows line up and of whose :data:`MIN_SWAPPED_MATCHES` or more matches
:data:`SWAPPED_SHARE_FEW` or more have a negative disparity look swapped (160x120 views given in the
wrong order gave 15 matches, all negative, and were not said to be swapped).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from tcstereo_cli.wording import plural

__all__ = ["MIN_MATCHES", "MIN_SWAPPED_MATCHES", "NEGATIVE_DISPARITY_PX", "ROW_OFFSET_PX", "SWAPPED_SHARE",
           "SWAPPED_SHARE_FEW", "RowCheck", "measure_rows", "row_warnings"]

#: fewer matches than this settle nothing
MIN_MATCHES = 20
#: a median vertical offset of the matches above this (pixels) means rows that do not line up
ROW_OFFSET_PX = 1.0
#: a match whose disparity is below minus this (pixels) has a negative disparity
NEGATIVE_DISPARITY_PX = 1.0
#: more than this share of the matches with a negative disparity means views that look swapped
SWAPPED_SHARE = 0.5
#: with fewer than MIN_MATCHES matches, at least this many of which at least this share are
#: negative, the views look swapped all the same
MIN_SWAPPED_MATCHES, SWAPPED_SHARE_FEW = 8, 0.9

_ORB_FEATURES = 1000
_ORB_FAST_THRESHOLD = 5  # low: synthetic and indoor frames have little contrast
_ORB_LEVELS = 8
_RATIO = 0.8  # Lowe's ratio test
_LK_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
_BACK_PX = 0.5  # a refined match tracked back must land this close to its left corner
_MOVE_PX = 3.0  # ... and lie this close to where ORB matched it (its corner's pyramid level's precision)


@dataclass(frozen=True)
class RowCheck:
    """What :func:`measure_rows` found.

    Attributes:
        matches: features matched between the views (after the checks of the module docstring).
        median_offset_px: median ``|y_right - y_left|`` of the matches, pixels; None without matches.
        negative_share: share (0 to 1) of the matches whose disparity ``x_left - x_right`` is below
            ``-NEGATIVE_DISPARITY_PX``; None without matches.
    """

    matches: int
    median_offset_px: float | None
    negative_share: float | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, for ``run.json``; :meth:`from_dict` reads it back."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RowCheck":
        """The figures of :meth:`to_dict` (other entries of ``d``, such as a frame number, are left out)."""
        return cls(int(d["matches"]), d["median_offset_px"], d["negative_share"])


def measure_rows(left: np.ndarray, right: np.ndarray) -> RowCheck:
    """The vertical offset and the sign of the disparity of features matched between two views.

    Args:
        left, right: ``[H, W, 3]`` RGB or ``[H, W]`` grey uint8 views of one size, as the method
            sees them (rectified); they are only read.
    Returns:
        :class:`RowCheck` (figures rounded to 0.001).
    """
    grey_left, grey_right = _grey(left), _grey(right)
    points_left, points_right = _refined(grey_left, grey_right, *_matched_corners(grey_left, grey_right))
    if len(points_left) == 0:
        return RowCheck(0, None, None)
    offset = np.abs(points_right[:, 1] - points_left[:, 1])
    disparity = points_left[:, 0] - points_right[:, 0]
    return RowCheck(len(points_left), round(float(np.median(offset)), 3),
                    round(float(np.mean(disparity < -NEGATIVE_DISPARITY_PX)), 3))


def row_warnings(check: RowCheck, frame: int, rectified: bool = False) -> list[str]:
    """What to say about the views of input frame ``frame`` given ``check``: rows that do not line up
    (a median offset above :data:`ROW_OFFSET_PX`), or else views that look swapped (a share of
    negative disparities above :data:`SWAPPED_SHARE`, meaningful only where the rows line up); with
    fewer than :data:`MIN_MATCHES` matches only views that look swapped beyond doubt (module docstring).
    ``rectified``: the views were rectified with a rig, which rows that do not line up then put in
    doubt (a transposed ``R`` gave a median offset of 11.9 px on 320x240 views, ``K1`` and ``K2``
    swapped 5.2 px)."""
    if check.median_offset_px is None or check.negative_share is None or check.matches < MIN_SWAPPED_MATCHES:
        return []
    if check.matches < MIN_MATCHES and not (check.median_offset_px <= ROW_OFFSET_PX
                                            and check.negative_share >= SWAPPED_SHARE_FEW):
        return []
    matches = plural(check.matches, "match", "matches")
    if check.median_offset_px > ROW_OFFSET_PX:
        ask = ("is the rig that of these cameras (K1 and K2 swapped, R transposed, R and T the other way round?), "
               "LEFT and RIGHT in that order?" if rectified else
               "is the calibration that of these frames, LEFT and RIGHT in that order?")
        return [f"the views' rows do not line up: median vertical offset {check.median_offset_px:.1f} px over "
                f"{matches} in frame {frame}: {ask}"]
    if check.negative_share > SWAPPED_SHARE:
        return [f"the views look swapped: {100 * check.negative_share:.0f} % of {matches} in frame {frame} have a "
                f"negative disparity (x_left - x_right below -{NEGATIVE_DISPARITY_PX:g} px): are LEFT and RIGHT in "
                "that order, and is the calibration that of these frames?"]
    return []


def _grey(image: np.ndarray) -> np.ndarray:
    """``[H, W]`` uint8 of an ``[H, W, 3]`` RGB or ``[H, W]`` grey view."""
    image = np.asarray(image)
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def _matched_corners(grey_left: np.ndarray, grey_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``([N, 2], [N, 2])`` float32 ``(x, y)`` of ORB corners of the left view and their matches in the
    right one that pass Lowe's ratio test."""
    orb = cv2.ORB_create(nfeatures=_ORB_FEATURES, fastThreshold=_ORB_FAST_THRESHOLD, nlevels=_ORB_LEVELS)
    corners_left, codes_left = orb.detectAndCompute(grey_left, None)
    corners_right, codes_right = orb.detectAndCompute(grey_right, None)
    if codes_left is None or codes_right is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(codes_left, codes_right, k=2)
    kept = [best for best, *rest in pairs if rest and best.distance < _RATIO * rest[0].distance]
    return (np.array([corners_left[m.queryIdx].pt for m in kept], np.float32).reshape(-1, 2),
            np.array([corners_right[m.trainIdx].pt for m in kept], np.float32).reshape(-1, 2))


def _refined(grey_left: np.ndarray, grey_right: np.ndarray, points_left: np.ndarray,
             points_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The matches ``points_left``, ``points_right`` (``[N, 2]`` float32) with the right points refined
    by Lucas-Kanade, those that track back to their left point and stay near their match only:
    ``([M, 2], [M, 2])``."""
    if len(points_left) == 0:
        return points_left, points_right
    ahead, found = _track(grey_left, grey_right, points_left, points_right)
    back, found_back = _track(grey_right, grey_left, ahead, points_left)
    keep = (found & found_back & (np.linalg.norm(back - points_left, axis=1) < _BACK_PX)
            & (np.linalg.norm(ahead - points_right, axis=1) < _MOVE_PX))
    return points_left[keep], ahead[keep]


def _track(grey_from: np.ndarray, grey_to: np.ndarray, points: np.ndarray,
           guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lucas-Kanade (11x11 window, two pyramid levels) of ``points`` ``[N, 2]`` float32 of ``grey_from``
    into ``grey_to``, started at ``guess`` ``[N, 2]``: ``([N, 2] float32 points, [N] bool found)``."""
    moved, status, _ = cv2.calcOpticalFlowPyrLK(
        grey_from, grey_to, points.reshape(-1, 1, 2), guess.reshape(-1, 1, 2).copy(), winSize=(11, 11), maxLevel=1,
        criteria=_LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    return moved.reshape(-1, 2), status.ravel() == 1
