"""geometry/row_check.py: the rows and the disparity sign of constructed pairs of views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tcstereo_cli.geometry.row_check import MIN_MATCHES, RowCheck, measure_rows, row_warnings


def _texture() -> np.ndarray:
    """``[140, 200, 3]`` uint8 RGB: blurred noise, a texture with corners at several scales."""
    noise = np.random.default_rng(5).uniform(0, 255, (140, 200)).astype(np.float32)
    grey = np.clip(cv2.GaussianBlur(noise, (0, 0), 1.5) * 4.0 - 382.0, 0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def _pair(disparity: int, row_offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``[120, 160, 3]`` views of the texture: the left pixel ``(x, y)`` is the right pixel
    ``(x - disparity, y + row_offset)``."""
    tex = _texture()
    left = tex[10:130, 20:180]
    right = tex[10 - row_offset:130 - row_offset, 20 + disparity:180 + disparity]
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def test_views_shifted_along_the_rows_line_up() -> None:
    left, right = _pair(6)
    check = measure_rows(left, right)
    assert check.matches >= 3 * MIN_MATCHES  # measured 402
    assert check.median_offset_px < 0.05 and check.negative_share == 0.0
    assert row_warnings(check, 0) == []
    # a scene at infinity (disparity 0) is neither misaligned nor swapped
    far = measure_rows(*_pair(0))
    assert far.median_offset_px < 0.05 and far.negative_share == 0.0 and row_warnings(far, 0) == []


def test_views_three_rows_apart_are_said_not_to_line_up() -> None:
    left, right = _pair(6, row_offset=3)
    check = measure_rows(left, right)
    assert check.median_offset_px == pytest.approx(3.0, abs=0.05)
    assert row_warnings(check, 7) == [
        f"the views' rows do not line up: median vertical offset 3.0 px over {check.matches} matches in frame 7: "
        "is the calibration that of these frames, LEFT and RIGHT in that order?"
    ]
    grey = measure_rows(cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY))
    assert grey == check  # grey views are measured as their RGB copies


def test_swapped_views_look_swapped() -> None:
    left, right = _pair(6)
    check = measure_rows(right, left)
    assert check.median_offset_px < 0.05 and check.negative_share == 1.0
    assert row_warnings(check, 0) == [
        f"the views look swapped: 100 % of {check.matches} matches in frame 0 have a negative disparity "
        "(x_left - x_right below -1 px): are LEFT and RIGHT in that order, and is the calibration that of these frames?"
    ]


def test_textureless_views_say_nothing() -> None:
    flat = np.full((120, 160, 3), 128, np.uint8)
    assert measure_rows(flat, flat) == RowCheck(0, None, None)
    assert row_warnings(RowCheck(0, None, None), 0) == []
    # too few matches to settle anything, however far apart they lie
    assert row_warnings(RowCheck(MIN_MATCHES - 1, 9.0, 1.0), 0) == []
    assert row_warnings(RowCheck(MIN_MATCHES, 9.0, 1.0), 0) != []


def test_few_matches_all_negative_on_lined_up_rows_look_swapped() -> None:
    """160x120 views given in the wrong order gave 15 matches, all with a negative disparity, and
    nothing was said (fewer than MIN_MATCHES); a few negative ones among few matches still settle nothing."""
    assert row_warnings(RowCheck(15, 0.1, 1.0), 2) == [
        "the views look swapped: 100 % of 15 matches in frame 2 have a negative disparity (x_left - x_right below "
        "-1 px): are LEFT and RIGHT in that order, and is the calibration that of these frames?"]
    assert row_warnings(RowCheck(15, 0.1, 0.8), 2) == []  # 12 of 15: not beyond doubt
    assert row_warnings(RowCheck(7, 0.1, 1.0), 2) == []  # too few
    left, right = _pair(6)
    crop = (slice(20, 92), slice(30, 126))  # 96x72 views: 16 matches
    small = measure_rows(right[crop], left[crop])
    assert 8 <= small.matches < MIN_MATCHES and small.negative_share == 1.0, small
    assert row_warnings(small, 0) != []
    ordered = measure_rows(left[crop], right[crop])
    assert 8 <= ordered.matches < MIN_MATCHES and ordered.negative_share == 0.0 and row_warnings(ordered, 0) == []


def test_the_figures_read_back_from_run_json() -> None:
    check = RowCheck(57, 20.758, 0.476)
    assert RowCheck.from_dict({"frame": 3, **check.to_dict()}) == check
    assert check.to_dict() == {"matches": 57, "median_offset_px": 20.758, "negative_share": 0.476}
