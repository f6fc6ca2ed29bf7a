"""Visibility test of the static-scene projection alignment (``gt_disp_next``).

Without flow, :func:`~tcstereo_cli.metrics.align_next_to_current` projects each pixel of frame t
into t+1 with t's ground-truth disparity and the poses; given t+1's ground truth it drops the
pixels hidden there (a z-buffer test), as the flow's validity mask drops them on the flow path.

Hand-built scene (camera: 48x32 px, fx = fy = 100, principal point (23.5, 15.5), baseline 0.5 m,
so ``fx B = 50`` and disparity = 50 / depth; frame t's camera is the world frame):

* background: the fronto-parallel plane Z = 50/3 m, disparity 3 px;
* a box whose front face is the plane Z = 5 m (disparity 10 px), X in [-0.4, 0.5] m,
  Y in [-0.3, 0.3] m: in frame t it covers columns 16..33 (its edges at x = 15.5 and 33.5)
  and rows 10..21 (edges at y = 9.5 and 21.5);
* frame t+1: the camera translated sideways by ``tx`` along +x (``tx`` < 0.5 m, so the box's
  sides never face the camera). A point at depth Z moves by ``-fx tx / Z`` px: the box by
  ``-20 tx``, the background by ``-6 tx``. Depths do not change, so converted disparities are
  the t+1 values themselves.

A background pixel ``(x, y)`` of t (``x`` outside 16..33 or ``y`` outside 10..21) lands at
``(x - 6 tx, y)``; it is hidden in t+1 when that lies on the moved box, i.e. ``y`` in 10..21 and
``15.5 - 20 tx < x - 6 tx < 33.5 - 20 tx``:

* ``tx = 0.15``: box shift 3 (box columns 13..30 in t+1, left edge 12.5), background shift 0.9:
  ``x > 13.4`` and not a box column of t: ``x`` in {14, 15}, 2 x 12 = 24 pixels. Column 13 lands
  at 12.1, between a background tap (12, weight 0.9) and a box tap (13, weight 0.1): visible,
  and kept although its bilinear sample (3.7) is nearer than the background (3).
* ``tx = 0.2``: box shift 4 (columns 12..29, left edge 11.5), background shift 1.2:
  ``x > 12.7``: ``x`` in {13, 14, 15}, 3 x 12 = 36 pixels. Column 13 lands at 11.8, taps 11
  (background, weight 0.2) and 12 (box, 0.8): on the box's side of the edge, dropped.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.metrics import aggregate, align_next_to_current, temporal_metrics

H, W = 32, 48
CALIB = StereoCalibration(fx=100.0, fy=100.0, cx=23.5, cy=15.5, baseline_m=0.5)
FB = 50.0
I4 = np.eye(4)
D_BG, D_BOX = 3.0, 10.0  # Z = 50/3 m and 5 m
BOX_ROWS = slice(10, 22)


def sideways(tx: float) -> np.ndarray:
    """``[4, 4]`` pose of a camera translated by ``tx`` metres along +x."""
    T = np.eye(4)
    T[0, 3] = tx
    return T


def box_scene(box_shift: int) -> np.ndarray:
    """``[H, W]`` disparity of the scene seen by a camera whose box image moved ``box_shift`` px left."""
    d = np.full((H, W), D_BG)
    d[BOX_ROWS, 16 - box_shift : 34 - box_shift] = D_BOX
    return d


def hidden_by_hand(columns: list[int]) -> np.ndarray:
    """``[H, W]`` bool: the background pixels of t hidden in t+1 (the box rows of ``columns``)."""
    m = np.zeros((H, W), dtype=bool)
    m[BOX_ROWS, columns] = True
    return m


@pytest.mark.parametrize(
    ("tx", "box_shift", "hidden_cols", "n_hidden"),
    [(0.15, 3, [14, 15], 24), (0.2, 4, [13, 14, 15], 36)],
)
def test_box_hides_exactly_the_background_worked_out_by_hand(
    tx: float, box_shift: int, hidden_cols: list[int], n_hidden: int
) -> None:
    gt_t, gt_next = box_scene(0), box_scene(box_shift)
    T_next = sideways(tx)
    a_old, v_old = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t)
    a_new, v_new = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t, gt_disp_next=gt_next)
    expected = hidden_by_hand(hidden_cols)
    assert expected.sum() == n_hidden
    # exactly those are dropped, nothing else changes validity
    np.testing.assert_array_equal(v_old & ~v_new, expected)
    assert not (v_new & ~v_old).any()
    # ... and every pixel kept keeps its value
    np.testing.assert_array_equal(a_new[v_new], a_old[v_new])
    assert np.all(a_new[~v_new] == 0)
    # the old alignment compared the hidden background with the box in front of it (column 13 at
    # tx = 0.2: 0.2 x 3 + 0.8 x 10 = 8.6)
    assert np.all(a_old[expected] > 8.5)


def test_box_scene_temporal_metrics_of_the_ground_truth() -> None:
    """tx = 0.15: only the visible column 13 (box rows), whose taps blend the box in (3.7 against 3),
    keeps a |Δd| (0.7 px); the old alignment also scores the 24 hidden pixels (|Δd| = 7 px)."""
    gt_t, gt_next = box_scene(0), box_scene(3)
    T_next = sideways(0.15)
    old = temporal_metrics(gt_t, gt_next, gt_t, I4, T_next, CALIB)["all"]
    new = temporal_metrics(gt_t, gt_next, gt_t, I4, T_next, CALIB, gt_disp_next=gt_next)["all"]
    assert old["n_valid"] - new["n_valid"] == 24
    np.testing.assert_allclose(new["abs_dd"] * new["n_valid"], 12 * 0.7, atol=1e-4)
    np.testing.assert_allclose(old["abs_dd"] * old["n_valid"], 12 * 0.7 + 24 * 7.0, atol=1e-4)
    assert new["abs_dd_gt3"] == 0.0 and old["abs_dd_gt3"] == pytest.approx(100.0 * 24 / old["n_valid"])


def test_flow_path_ignores_gt_disp_next() -> None:
    """With flow, the flow's mask rules: a ``gt_disp_next`` (even one that would hide every pixel) changes nothing."""
    gt_t = box_scene(0)
    T_next = sideways(0.15)
    flow = np.zeros((H, W, 2))
    flow[..., 0] = np.where(gt_t == D_BOX, -3.0, -0.9)
    flow_valid = np.ones((H, W), dtype=bool)
    flow_valid[BOX_ROWS, [14, 15]] = False
    everything_near = np.full((H, W), 40.0)
    gt_next = box_scene(3)
    a, v = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t, flow_t_to_next=flow, flow_valid=flow_valid)
    a2, v2 = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t, flow_t_to_next=flow,
                                   flow_valid=flow_valid, gt_disp_next=everything_near)
    np.testing.assert_array_equal(v, v2)
    np.testing.assert_array_equal(a, a2)
    r = temporal_metrics(gt_t, gt_next, gt_t, I4, T_next, CALIB, flow_t_to_next=flow, flow_valid=flow_valid)
    r2 = temporal_metrics(gt_t, gt_next, gt_t, I4, T_next, CALIB, flow_t_to_next=flow, flow_valid=flow_valid,
                          gt_disp_next=everything_near)
    assert r == r2


def test_slanted_plane_drops_nothing() -> None:
    """A slanted plane seen after a rotation and a translation hides nothing of itself: the bilinear sample
    of an affine disparity is exact, so no visible pixel fails the test however steep the slant."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    gt_t = 4.0 + 0.4 * x + 0.1 * y  # 1/z affine in the image: a plane; 4..26 px across the image
    n = np.array([0.4 * 100.0, 0.1 * 100.0, 4.0 + 0.4 * 23.5 + 0.1 * 15.5]) / FB  # plane n . P = 1 in camera t
    R = Rotation.from_euler("xy", (1.0, -3.0), degrees=True).as_matrix()
    t = np.array([0.3, -0.1, 0.2])
    n_next = R.T @ n / (1.0 - n @ t)  # the plane in camera t+1 (P = R Q + t)
    rays = np.stack([(x - 23.5) / 100.0, (y - 15.5) / 100.0, np.ones_like(x)], axis=-1)
    gt_next = FB * (rays @ n_next)
    assert gt_next.min() > 0
    T_next = np.eye(4)
    T_next[:3, :3], T_next[:3, 3] = R, t
    _, v_old = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t)
    _, v_new = align_next_to_current(gt_next, I4, T_next, CALIB, gt_disp_t=gt_t, gt_disp_next=gt_next)
    assert v_old.sum() > 0.5 * H * W
    np.testing.assert_array_equal(v_new, v_old)


def test_gt_disp_next_without_ground_truth_there_drops_nothing_and_shape_is_checked() -> None:
    gt_t = box_scene(0)
    _, v_old = align_next_to_current(box_scene(3), I4, sideways(0.15), CALIB, gt_disp_t=gt_t)
    no_truth = np.zeros((H, W))  # 0 = no ground truth: nothing can be tested, nothing is dropped
    _, v_new = align_next_to_current(box_scene(3), I4, sideways(0.15), CALIB, gt_disp_t=gt_t, gt_disp_next=no_truth)
    np.testing.assert_array_equal(v_new, v_old)
    with pytest.raises(ValueError, match="gt_disp_next"):
        align_next_to_current(box_scene(3), I4, sideways(0.15), CALIB, gt_disp_t=gt_t,
                              gt_disp_next=np.zeros((H, W - 1)))
    with pytest.raises(ValueError, match="gt_disp_next"):
        temporal_metrics(gt_t, gt_t, gt_t, I4, I4, CALIB, gt_disp_next=np.zeros((H + 1, W)))


# --- a generated sequence: the projection with the test agrees with the flow path ---------------
# hard preset, seed 1, static, 64x48, 3 frames (2 pairs), ground truth scored as the prediction.
# Measured: flow |Δd| 0.0871 px over 4457 px; projection with gt_disp_next 0.0818 px over 4442 px;
# without it 0.3475 px over 4802 px (the hidden pixels compared with their occluders).
AGREE_PX = 0.02  # |Δd| of the projection with the test against the flow path (measured 0.005)
WORSE_PX = 0.15  # how much worse the projection without the test must be (measured 0.26)


def test_generated_sequence_projection_agrees_with_flow() -> None:
    from tcstereo_cli.synth.sequence import SequenceConfig, SyntheticSequence

    seq = SyntheticSequence(SequenceConfig(frames=3, width=64, height=48, seed=1, preset="hard", dynamic=False))
    frames = list(seq.frames())
    T, calib = seq.T_world_cam, seq.calibration
    flow, old, new = [], [], []
    for a, b in zip(frames[:-1], frames[1:]):
        args = (a.disp, b.disp, a.disp, T[a.index], T[b.index], calib)
        flow.append(temporal_metrics(*args, flow_t_to_next=a.flow, flow_valid=a.flow_valid)["all"])
        old.append(temporal_metrics(*args)["all"])
        new.append(temporal_metrics(*args, gt_disp_next=b.disp)["all"])
    f, o, n = (aggregate(s, "temporal") for s in (flow, old, new))
    assert abs(n["abs_dd"] - f["abs_dd"]) < AGREE_PX
    assert abs(n["n_valid"] - f["n_valid"]) < 0.01 * f["n_valid"]  # the same pixels, but for ~0.3 %
    assert o["abs_dd"] > f["abs_dd"] + WORSE_PX
    assert o["abs_dd_gt3"] > n["abs_dd_gt3"] + 1.0


def test_poses_that_do_not_fit_the_ground_truth_hide_nothing() -> None:
    """A camera read as moving back 0.5 m where the ground truth shows it still (a plane at 3 px in
    both frames): every pixel of t lands behind t+1's surface (2.913 px against 3), which a z-buffer test
    would take for occlusion of the whole view. Misalignment is no occlusion: nothing is hidden, and the
    pair's |Δd| is that of the poses, t+1's plane converted into camera t (50 / (16.67 - 0.5) = 3.093 px
    against 3), as the flow path would score it."""
    gt = np.full((H, W), D_BG)
    back = sideways(0.0)
    back[2, 3] = -0.5  # camera t+1 0.5 m behind camera t: Z 16.67 -> 17.17 m, d 3 -> 2.913 px
    _, v_old = align_next_to_current(gt, I4, back, CALIB, gt_disp_t=gt)
    aligned, v_new = align_next_to_current(gt, I4, back, CALIB, gt_disp_t=gt, gt_disp_next=gt)
    assert v_old.sum() > 0.5 * H * W
    np.testing.assert_array_equal(v_new, v_old)
    assert float(np.median(np.abs(aligned[v_new] - D_BG))) == pytest.approx(FB / (FB / D_BG - 0.5) - D_BG, abs=1e-4)


@pytest.mark.parametrize("unscored", ["invalid", "beyond max_disp"])
def test_pixels_without_scored_ground_truth_do_not_switch_the_test_off(unscored: str) -> None:
    """The box scene of tx = 0.15 with 60 % of frame t's pixels (columns 0-12 and 30-47 but the box rows'
    hidden columns) without ground truth, or beyond --max-disp: they are not scored, so they count in
    neither side of the majority rule, and the 24 hidden pixels are still dropped, as with dense truth."""
    gt_t, gt_next = box_scene(0), box_scene(3)
    gt_t[:, :13] = gt_t[:, 30:] = 0.0 if unscored == "invalid" else 250.0
    max_disp = 192.0
    _, v_old = align_next_to_current(gt_next, I4, sideways(0.15), CALIB, gt_disp_t=gt_t, max_disp=max_disp)
    _, v_new = align_next_to_current(gt_next, I4, sideways(0.15), CALIB, gt_disp_t=gt_t, max_disp=max_disp,
                                     gt_disp_next=gt_next)
    assert (~v_old).sum() > 0.6 * H * W  # the unscored pixels, and those falling out of view
    np.testing.assert_array_equal(v_old & ~v_new, hidden_by_hand([14, 15]))
