"""Accuracy metrics, bilinear sampling and pooling, on small hand-worked arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcstereo_cli.metrics import (
    aggregate,
    bilinear_sample,
    depth_edges,
    disparity_metrics,
    region_metrics,
    valid_disparity,
)

# 2x3 case worked by hand:
#   gt   = [[1,   2,   0 ], [10, 100, 50]]   (0 = invalid -> 5 valid pixels)
#   pred = [[1.5, 4.5, 7 ], [14, 104, 0 ]]   (0 = no prediction -> scored as 0)
#   |e|  = [[0.5, 2.5, - ], [4,   4,   50]]
# epe = 61/5 = 12.2; >1px: 4/5; >3px: 3/5; D1 (>3 and >5% of gt): 4>0.5 yes, 4>5 no, 50>2.5 yes -> 2/5
GT = np.array([[1.0, 2.0, 0.0], [10.0, 100.0, 50.0]], dtype=np.float32)
PRED = np.array([[1.5, 4.5, 7.0], [14.0, 104.0, 0.0]], dtype=np.float32)


def test_disparity_metrics_hand_worked_2x3() -> None:
    r = disparity_metrics(PRED, GT)
    assert r["n_valid"] == 5
    assert r["epe"] == pytest.approx(12.2)
    assert r["bad1"] == pytest.approx(80.0)
    assert r["bad3"] == pytest.approx(60.0)
    assert r["d1"] == pytest.approx(40.0)
    assert r["density"] == pytest.approx(80.0)


def test_d1_differs_from_bad3_for_large_disparity() -> None:
    # gt 100, error 4: above 3 px but below 5 % of 100 -> counted by >3px, not by D1.
    r = disparity_metrics(np.array([[104.0]]), np.array([[100.0]]))
    assert r["bad3"] == 100.0
    assert r["d1"] == 0.0
    # gt 10, error 4: both.
    r = disparity_metrics(np.array([[14.0]]), np.array([[10.0]]))
    assert r["bad3"] == 100.0 and r["d1"] == 100.0
    # gt 100, error 6: both (6 > 5).
    r = disparity_metrics(np.array([[94.0]]), np.array([[100.0]]))
    assert r["d1"] == 100.0


def test_max_disp_and_mask_restrict_valid_pixels() -> None:
    r = disparity_metrics(PRED, GT, max_disp=60.0)  # drops gt = 100
    assert r["n_valid"] == 4
    assert r["epe"] == pytest.approx((0.5 + 2.5 + 4 + 50) / 4)
    assert r["bad3"] == pytest.approx(50.0)
    assert r["d1"] == pytest.approx(50.0)
    mask = np.array([[True, True, True], [True, False, False]])
    r = disparity_metrics(PRED, GT, mask=mask)
    assert r["n_valid"] == 3
    assert r["epe"] == pytest.approx((0.5 + 2.5 + 4) / 3)
    assert r["bad1"] == pytest.approx(200.0 / 3)


def test_non_finite_values() -> None:
    gt = np.array([[np.nan, np.inf, 5.0, 5.0]])
    pred = np.array([[1.0, 1.0, np.nan, 6.0]])
    r = disparity_metrics(pred, gt)
    assert r["n_valid"] == 2
    assert r["epe"] == pytest.approx((5.0 + 1.0) / 2)  # NaN prediction scored as 0
    assert r["density"] == pytest.approx(50.0)
    np.testing.assert_array_equal(valid_disparity(gt), [[False, False, True, True]])


def test_no_valid_pixel_gives_nan() -> None:
    r = disparity_metrics(np.ones((2, 2)), np.zeros((2, 2)))
    assert r["n_valid"] == 0 and math.isnan(r["epe"]) and math.isnan(r["bad3"])


def test_shape_checks() -> None:
    with pytest.raises(ValueError, match=r"\[2, 2\]"):
        disparity_metrics(np.ones((2, 2)), np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"\[H, W\]"):
        disparity_metrics(np.ones((1, 2, 2)), np.ones((1, 2, 2)))


def test_region_metrics_split_occluded() -> None:
    occ = np.array([[False, False, False], [False, True, True]])
    r = region_metrics(PRED, GT, occ=occ)
    assert set(r) == {"all", "noc", "occ"}
    assert r["noc"]["n_valid"] == 3 and r["occ"]["n_valid"] == 2
    assert r["occ"]["epe"] == pytest.approx(27.0)
    assert r["all"]["n_valid"] == r["noc"]["n_valid"] + r["occ"]["n_valid"]
    assert set(region_metrics(PRED, GT)) == {"all"}


def test_depth_edges_hand_worked() -> None:
    # a 5 px step between columns 2 and 3; 0.5 px steps elsewhere; one invalid pixel
    gt = np.array([[10.0, 10.5, 11.0, 16.0, 16.5, 17.0]] * 3)
    gt[2, 5] = 0.0
    at_step = np.zeros(gt.shape, dtype=bool)
    at_step[:, 2:4] = True  # both sides of the step, every row
    np.testing.assert_array_equal(depth_edges(gt, jump=1.0, radius=0), at_step)
    # radius 1 reaches one more column each side, radius 2 every column; the invalid pixel never counts
    near = np.zeros(gt.shape, dtype=bool)
    near[:, 1:5] = True
    np.testing.assert_array_equal(depth_edges(gt, jump=1.0, radius=1), near)
    wide = np.ones(gt.shape, dtype=bool)
    wide[2, 5] = False
    np.testing.assert_array_equal(depth_edges(gt, jump=1.0, radius=2), wide)
    # the step is no edge under a 6 px threshold; a valid pixel next to an invalid one is none either
    assert not depth_edges(gt, jump=6.0, radius=2).any()
    # a step between rows works the same way
    np.testing.assert_array_equal(depth_edges(gt.T, jump=1.0, radius=0), at_step.T)


def test_bilinear_sample_values_and_validity() -> None:
    img = np.array([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]])
    valid = np.array([[True, True, True], [True, True, False]])
    xy = np.array([[0.5, 0.5], [2.0, 0.0], [1.0, 0.25], [1.5, 0.5], [-0.5, 0.0], [np.nan, 0.0], [2.0, 1.0]])
    v, ok = bilinear_sample(img, valid, xy)
    np.testing.assert_array_equal(ok, [True, True, True, False, False, False, False])
    # (0.5, 0.5): mean of 0, 1, 10, 11; (2, 0) on the last column, exact; (1, 0.25): 1 + 0.25*10
    np.testing.assert_allclose(v[:3], [5.5, 2.0, 3.5])
    assert np.all(v[~ok] == 0)


def test_bilinear_sample_ignores_nan_and_inf_under_invalid_or_unused_taps() -> None:
    # the invalid pixels hold NaN and inf; a point that needs only valid taps stays finite
    img = np.array([[1.0, np.nan], [3.0, np.inf]])
    valid = np.array([[True, False], [True, False]])
    v, ok = bilinear_sample(img, valid, np.array([[0.0, 0.0], [0.0, 0.5], [0.5, 0.0]]))
    np.testing.assert_array_equal(ok, [True, True, False])
    np.testing.assert_allclose(v, [1.0, 2.0, 0.0])


def test_aggregate_disparity_epe_is_mean_of_frame_means_rates_pixel_weighted() -> None:
    frames = [
        {"epe": 1.0, "bad1": 10.0, "n_valid": 10},
        {"epe": 3.0, "bad1": 50.0, "n_valid": 30},
        {"epe": float("nan"), "bad1": float("nan"), "n_valid": 0},  # skipped
    ]
    agg = aggregate(frames, "disparity")
    assert agg["epe"] == pytest.approx(2.0)  # not the pixel-weighted 2.5
    assert agg["bad1"] == pytest.approx((1 + 15) / 40 * 100)
    assert agg["n_valid"] == 40 and agg["n_frames"] == 2


def test_aggregate_temporal_is_pixel_weighted() -> None:
    pairs = [{"abs_dd": 1.0, "relu_de": 0.0, "n_valid": 10}, {"abs_dd": 3.0, "relu_de": 2.0, "n_valid": 30}]
    agg = aggregate(pairs, "temporal")
    assert agg["abs_dd"] == pytest.approx(2.5)
    assert agg["relu_de"] == pytest.approx(1.5)
    empty = aggregate([], "temporal")
    assert empty["n_valid"] == 0 and empty["n_frames"] == 0
    with pytest.raises(ValueError, match="kind"):
        aggregate(pairs, "bogus")  # type: ignore[arg-type]
