"""ATE (Umeyama alignment) and RPE on trajectories with known transforms and drift."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.trajectory_metrics import absolute_trajectory_error, relative_pose_error, umeyama_alignment


def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def compose_steps(steps: list[np.ndarray]) -> np.ndarray:
    """Camera-to-world trajectory from relative motions (``T_i+1 = T_i @ step_i``), starting at I."""
    out = [np.eye(4)]
    for s in steps:
        out.append(out[-1] @ s)
    return np.stack(out)


def curved_steps(n: int, step_m: float = 0.1, yaw_deg: float = 3.0, extra: np.ndarray | None = None) -> list[np.ndarray]:
    """Forward steps of ``step_m`` along z with a yaw turn and a little pitch each step."""
    R = Rotation.from_euler("yx", [yaw_deg, 0.5], degrees=True).as_matrix()
    t = np.array([0.01, -0.005, step_m])
    return [pose(R if extra is None else R @ extra, t) for _ in range(n)]


def test_umeyama_recovers_known_similarity() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    R = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    dst = 1.7 * src @ R.T + np.array([1.0, -2.0, 0.5])
    s, R_est, t = umeyama_alignment(src, dst, with_scale=True)
    assert s == pytest.approx(1.7)
    np.testing.assert_allclose(R_est, R, atol=1e-10)
    np.testing.assert_allclose(t, [1.0, -2.0, 0.5], atol=1e-10)
    s, R_est, _ = umeyama_alignment(src, src @ R.T, with_scale=False)
    assert s == 1.0 and np.linalg.det(R_est) == pytest.approx(1.0)
    np.testing.assert_allclose(R_est, R, atol=1e-10)
    # a mirrored target still gets a proper rotation, never a reflection
    _, R_m, _ = umeyama_alignment(src, src * np.array([1, 1, -1]), with_scale=False)
    assert np.linalg.det(R_m) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="coincide"):
        umeyama_alignment(np.zeros((3, 3)), src[:3], with_scale=True)


def test_ate_sim3_of_scaled_rotated_copy_is_zero() -> None:
    ref = compose_steps(curved_steps(30))
    G = pose(Rotation.from_euler("zyx", [40, -25, 10], degrees=True).as_matrix(), np.array([3.0, -1.0, 2.0]))
    est = G @ ref  # rigidly moved copy
    est[:, :3, 3] *= 0.4  # ... and scaled (scale about the new origin)
    sim3 = absolute_trajectory_error(est, ref, align="sim3")
    assert sim3["rmse"] < 1e-9 and sim3["max"] < 1e-9
    assert sim3["scale"] == pytest.approx(2.5)
    assert sim3["n"] == 31
    # rigid alignment cannot undo the scale
    assert absolute_trajectory_error(est, ref, align="se3")["rmse"] > 0.1
    # ... but does undo a rigid motion
    assert absolute_trajectory_error(G @ ref, ref, align="se3")["rmse"] < 1e-9


def test_ate_without_alignment_hand_worked() -> None:
    ref = np.stack([pose(np.eye(3), np.array([float(i), 0.0, 0.0])) for i in range(4)])
    est = ref.copy()
    est[:, 1, 3] += [0.0, 0.0, 0.3, 0.4]  # offsets 0, 0, 0.3, 0.4 m
    r = absolute_trajectory_error(est, ref, align="none")
    assert r["rmse"] == pytest.approx(np.sqrt((0.09 + 0.16) / 4))
    assert r["mean"] == pytest.approx(0.175)
    assert r["median"] == pytest.approx(0.15)
    assert r["max"] == pytest.approx(0.4)


def test_rpe_with_one_percent_scale_drift() -> None:
    steps = curved_steps(20)
    ref = compose_steps(steps)
    drifted = [pose(s[:3, :3], 1.01 * s[:3, 3]) for s in steps]
    est = compose_steps(drifted)
    r = relative_pose_error(est, ref)
    assert r["trans_pct"] == pytest.approx(1.0, abs=1e-9)
    assert r["rot_deg_per_m"] == pytest.approx(0.0, abs=1e-9)
    assert r["n_pairs"] == 20
    step_len = np.linalg.norm([0.01, -0.005, 0.1])
    assert r["distance_m"] == pytest.approx(20 * step_len)
    assert r["trans_mean_m"] == pytest.approx(0.01 * step_len)
    np.testing.assert_allclose(r["per_pair"]["trans_pct"], 1.0, atol=1e-9)
    # the same drift over 2-frame pairs is still 1 %
    assert relative_pose_error(est, ref, delta=2)["trans_pct"] == pytest.approx(1.0, abs=1e-9)


def test_rpe_rotation_drift_in_degrees_per_metre() -> None:
    steps = curved_steps(10)
    extra = Rotation.from_euler("z", 0.2, degrees=True).as_matrix()  # 0.2 deg per step
    est = compose_steps(curved_steps(10, extra=extra))
    r = relative_pose_error(est, compose_steps(steps))
    step_len = np.linalg.norm([0.01, -0.005, 0.1])
    assert r["rot_mean_deg"] == pytest.approx(0.2)
    assert r["rot_deg_per_m"] == pytest.approx(0.2 / step_len)
    assert r["trans_pct"] == pytest.approx(0.0, abs=1e-9)


def test_rpe_static_reference_and_argument_checks() -> None:
    ref = np.stack([np.eye(4)] * 3)
    r = relative_pose_error(ref, ref)
    assert np.isnan(r["trans_pct"]) and r["trans_mean_m"] == 0.0
    with pytest.raises(ValueError, match="same number"):
        relative_pose_error(np.stack([np.eye(4)] * 4), ref)
    with pytest.raises(ValueError, match=r"\[N, 4, 4\]"):
        absolute_trajectory_error(np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="delta"):
        relative_pose_error(ref, ref, delta=0)
    with pytest.raises(ValueError, match="align"):
        absolute_trajectory_error(ref, ref, align="affine")  # type: ignore[arg-type]
