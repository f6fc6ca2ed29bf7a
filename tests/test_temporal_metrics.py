"""Temporal alignment and |Δd| / ReLU(Δe) on constructed two-frame scenes with known motion.

Camera: 48x32 pixels, fx = fy = 100, principal point at the image centre
(23.5, 15.5), baseline 0.5 m, so ``fx * B = 50`` and disparity = 50 / depth.
Frame t is the world frame (``T_world_cam_t = I``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.geometry.camera import StereoCalibration
from tcstereo_cli.metrics import align_next_to_current, self_consistency, temporal_metrics

H, W = 32, 48
CALIB = StereoCalibration(fx=100.0, fy=100.0, cx=23.5, cy=15.5, baseline_m=0.5)
FB = 50.0
I4 = np.eye(4)


def translation(tx: float, ty: float, tz: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (tx, ty, tz)
    return T


def full(value: float) -> np.ndarray:
    return np.full((H, W), value, dtype=np.float64)


# --- fronto-parallel plane at Z = 5 m, camera moves forward by 1 m -----------------------
# d(t) = 50/5 = 10 px, d(t+1) = 50/(5-1) = 12.5 px. A pixel p of t lands at
# c + 1.25 (p - c) in t+1; it is in view (every bilinear tap inside) for
# x in 5..42 (38 columns: x=4 -> -0.875, x=43 -> 47.875 needs column 48) and
# y in 4..27 (24 rows: y=3 -> -0.125, y=28 -> 31.125 needs row 32): 912 pixels.
Z, TZ = 5.0, 1.0
FORWARD = translation(0, 0, TZ)
N_FORWARD = 38 * 24


def test_forward_motion_perfect_prediction_is_consistent() -> None:
    gt_t = full(FB / Z)
    pred_next = full(FB / (Z - TZ))
    aligned, valid = align_next_to_current(pred_next, I4, FORWARD, CALIB, gt_disp_t=gt_t)
    assert valid.sum() == N_FORWARD
    cols = np.where(valid.any(axis=0))[0]
    rows = np.where(valid.any(axis=1))[0]
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (5, 42, 4, 27)
    np.testing.assert_allclose(aligned[valid], 10.0, atol=1e-4)
    assert np.all(aligned[~valid] == 0)

    r = temporal_metrics(gt_t, pred_next, gt_t, I4, FORWARD, CALIB)["all"]
    assert r["n_valid"] == N_FORWARD
    assert r["abs_dd"] < 1e-4 and r["relu_de"] < 1e-4
    assert r["abs_dd_gt1"] == 0.0 and r["de_gt1"] == 0.0


def test_forward_motion_known_error_values() -> None:
    gt_t = full(FB / Z)
    # A t+1 prediction that becomes 11 px (= gt + 1) once moved into camera t:
    # depth in camera t 50/11, so depth in camera t+1 50/11 - 1 = 39/11, disparity 550/39.
    pred_next = full(550.0 / 39.0)
    perfect_t = temporal_metrics(gt_t, pred_next, gt_t, I4, FORWARD, CALIB)["all"]
    # d(t) = g: |Δd| = 1, Δe = |11 - 10| - 0 = 1 everywhere (not > 1 px)
    assert perfect_t["abs_dd"] == pytest.approx(1.0, abs=1e-4)
    assert perfect_t["relu_de"] == pytest.approx(1.0, abs=1e-4)
    assert perfect_t["de_gt1"] == 0.0

    # d(t) = g + 0.5 on the left half (x < 24), g + 3 on the right half; 19 valid columns each.
    pred_t = full(10.5)
    pred_t[:, 24:] = 13.0
    occ = np.zeros((H, W), dtype=bool)
    occ[:, :24] = True
    r = temporal_metrics(pred_t, pred_next, gt_t, I4, FORWARD, CALIB, occ=occ)
    # left: |Δd| = 0.5, Δe = 1 - 0.5 = 0.5; right: |Δd| = 2, Δe = 1 - 3 = -2 -> ReLU 0
    assert r["all"]["n_valid"] == N_FORWARD
    assert r["all"]["abs_dd"] == pytest.approx(1.25, abs=1e-4)
    assert r["all"]["relu_de"] == pytest.approx(0.25, abs=1e-4)
    assert r["all"]["abs_dd_gt1"] == pytest.approx(50.0)
    assert r["all"]["abs_dd_gt3"] == 0.0
    assert r["occ"]["n_valid"] == 19 * 24
    assert r["occ"]["relu_de"] == pytest.approx(0.5, abs=1e-4)
    assert r["occ"]["abs_dd"] == pytest.approx(0.5, abs=1e-4)


# --- pure sideways translation: depth unchanged, pixels shift by fx * tx / Z -------------

def ramp() -> np.ndarray:
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    return 10.0 + 0.05 * x + 0.02 * y


@pytest.mark.parametrize("shift", [2.0, 1.5])
def test_sideways_translation_shifts_by_known_amount(shift: float) -> None:
    tx = shift * Z / CALIB.fx  # camera moves right, the scene moves left by `shift` px
    pred_next = ramp()
    aligned, valid = align_next_to_current(pred_next, I4, translation(tx, 0, 0), CALIB, gt_disp_t=full(FB / Z))
    # x - shift >= 0 needed: columns 2..47 for both shifts
    assert valid.sum() == 46 * H
    assert not valid[:, :2].any() and valid[:, 2:].all()
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    expected = 10.0 + 0.05 * (x - shift) + 0.02 * y  # the ramp is linear: bilinear is exact
    np.testing.assert_allclose(aligned[valid], expected[valid], atol=1e-4)


# --- slanted plane, rotation + translation: flow path vs depth path ------------------------
# In camera t the plane is n . P = 1 with 1/z = (8 + 0.05 x + 0.03 y) / 50, i.e.
# n = (0.05 fx, 0.03 fy, 8 + 0.05 cx + 0.03 cy) / 50.

R_MOTION = Rotation.from_euler("y", 2.0, degrees=True).as_matrix()
T_MOTION = np.array([0.05, -0.02, 0.3])


def slanted_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """gt_t, T_world_next, the true disparity of t+1, the true flow t -> t+1 (all by hand)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    gt_t = 8.0 + 0.05 * x + 0.03 * y
    T_next = np.eye(4)
    T_next[:3, :3] = R_MOTION
    T_next[:3, 3] = T_MOTION
    fx, fy, cx, cy = CALIB.fx, CALIB.fy, CALIB.cx, CALIB.cy
    # flow: lift, express in camera t+1 (R^T (P - t)), project
    z = FB / gt_t
    P = np.stack([(x - cx) / fx * z, (y - cy) / fy * z, z], axis=-1)
    Q = (P - T_MOTION) @ R_MOTION  # row-vector form of R^T (P - t)
    flow = np.stack([fx * Q[..., 0] / Q[..., 2] + cx - x, fy * Q[..., 1] / Q[..., 2] + cy - y], axis=-1)
    # disparity of t+1: with P = R Q + t the plane is (R^T n) . Q = 1 - n . t
    n = np.array([0.05 * fx, 0.03 * fy, 8.0 + 0.05 * cx + 0.03 * cy]) / FB
    n_next = R_MOTION.T @ n / (1.0 - n @ T_MOTION)
    rays = np.stack([(x - cx) / fx, (y - cy) / fy, np.ones_like(x)], axis=-1)
    disp_next = FB * (rays @ n_next)
    return gt_t, T_next, disp_next, flow


def test_flow_path_agrees_with_depth_path_on_static_scene() -> None:
    gt_t, T_next, disp_next, flow = slanted_scene()
    a_depth, v_depth = align_next_to_current(disp_next, I4, T_next, CALIB, gt_disp_t=gt_t)
    a_flow, v_flow = align_next_to_current(disp_next, I4, T_next, CALIB, gt_disp_t=gt_t, flow_t_to_next=flow)
    assert v_depth.sum() > 0.5 * H * W
    np.testing.assert_array_equal(v_depth, v_flow)
    np.testing.assert_allclose(a_depth[v_depth], a_flow[v_flow], atol=1e-5)
    # a perfect prediction is consistent (bilinear error of the non-affine converted map ~2e-6 px)
    np.testing.assert_allclose(a_depth[v_depth], gt_t[v_depth], atol=1e-4)
    r = temporal_metrics(gt_t, disp_next, gt_t, I4, T_next, CALIB, flow_t_to_next=flow)["all"]
    assert r["abs_dd"] < 1e-4 and r["n_valid"] == v_depth.sum()


def test_flow_follows_moving_content_and_flow_valid_masks() -> None:
    # static camera, the content moves 3 px right: only the flow can align it
    pred_next = ramp()
    flow = np.zeros((H, W, 2))
    flow[..., 0] = 3.0
    flow_valid = np.ones((H, W), dtype=bool)
    flow_valid[0, :] = False
    aligned, valid = align_next_to_current(pred_next, I4, I4, CALIB, flow_t_to_next=flow, flow_valid=flow_valid)
    assert valid.sum() == (H - 1) * (W - 3)
    np.testing.assert_allclose(aligned[1:, :-3], pred_next[1:, 3:], atol=1e-9)


def test_holes_are_scored_and_invalid_ground_truth_is_excluded() -> None:
    """As the reference (SPEC section 9): every pixel with ground truth counts, a hole in
    either prediction as disparity 0 (lifted at t+1 as the smallest disparity, 1e-3)."""
    gt_t = full(10.0)
    gt_t[0, 0] = 0.0  # no ground truth: left out
    pred_next = full(10.0)
    pred_next[5, 7] = 0.0  # a hole at t+1: aligned as 1e-3 (static camera)
    aligned, valid = align_next_to_current(pred_next, I4, I4, CALIB, gt_disp_t=gt_t)
    assert not valid[0, 0] and valid.sum() == H * W - 1
    assert aligned[5, 7] == pytest.approx(1e-3)
    others = valid.copy()
    others[5, 7] = False
    np.testing.assert_allclose(aligned[others], 10.0)
    pred_t = full(10.0)
    pred_t[2, 3] = np.nan  # a hole at t: disparity 0
    r = temporal_metrics(pred_t, pred_next, gt_t, I4, I4, CALIB)["all"]
    n = H * W - 1
    assert r["n_valid"] == n
    # |Δd|: 10 - 1e-3 at (5, 7), 10 at (2, 3); Δe: +9.999 at (5, 7) (worse at t+1), -10 at (2, 3)
    assert r["abs_dd"] == pytest.approx((9.999 + 10.0) / n)
    assert r["relu_de"] == pytest.approx(9.999 / n)
    assert r["abs_dd_gt3"] == pytest.approx(200.0 / n) and r["de_gt5"] == pytest.approx(100.0 / n)
    r = temporal_metrics(full(10.0), full(10.0), full(10.0), I4, I4, CALIB, max_disp=10.0)["all"]
    assert r["n_valid"] == 0
    # self-consistency has no truth to score a hole against: it leaves the hole's pixel out
    s = self_consistency(pred_t, pred_next, I4, I4, CALIB)
    assert s["n_valid"] == H * W - 2 and s["abs_dd"] == 0.0


def test_camera_behind_gives_invalid() -> None:
    # the camera jumps 10 m forward, past the plane at 5 m: nothing is in front of it
    _, valid = align_next_to_current(full(10.0), I4, translation(0, 0, 10.0), CALIB, gt_disp_t=full(10.0))
    assert not valid.any()


def test_self_consistency_zero_on_perfect_prediction() -> None:
    gt_t, T_next, disp_next, _ = slanted_scene()
    r = self_consistency(gt_t, disp_next, I4, T_next, CALIB)
    assert r["n_valid"] > 0.5 * H * W
    assert r["abs_dd"] < 1e-4 and r["abs_dd_gt1"] == 0.0
    # a prediction of t+1 off by a large amount is inconsistent
    bad = self_consistency(gt_t, disp_next + 4.0, I4, T_next, CALIB)
    assert bad["abs_dd"] > 3.0 and bad["abs_dd_gt3"] == pytest.approx(100.0)
    f = self_consistency(full(FB / Z), full(FB / (Z - TZ)), I4, FORWARD, CALIB)
    assert f["n_valid"] == N_FORWARD and f["abs_dd"] < 1e-4


def test_alignment_argument_checks() -> None:
    with pytest.raises(ValueError, match="gt_disp_t"):
        align_next_to_current(full(1.0), I4, I4, CALIB)
    with pytest.raises(ValueError, match=r"\[3, 3\]"):
        align_next_to_current(full(1.0), np.eye(3), I4, CALIB, gt_disp_t=full(1.0))
    with pytest.raises(ValueError, match=r"\[32, 48, 2\]"):
        align_next_to_current(full(1.0), I4, I4, CALIB, flow_t_to_next=np.zeros((H, W)))
