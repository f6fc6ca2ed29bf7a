"""Trajectory accuracy: absolute trajectory error after alignment, relative pose error per step.

Poses are ``T_world_cam`` (camera-to-world) 4x4 float64 matrices, one per frame;
the estimate and the reference are matched by index. Translations in metres,
rotations in degrees.

* ATE: the estimated camera centres are aligned to the reference ones by the
  least-squares similarity (``"sim3"``) or rigid (``"se3"``) transform of
  Umeyama (1991), then the Euclidean distances between matched centres are
  summarised (RMSE, mean, median, max). The similarity is undefined when either
  trajectory's centres all coincide (:func:`centres_coincide`: a camera that turns in
  place or stands still): no scale relates a point to a path (against a still
  reference the least-squares scale is 0, which shrinks the estimate onto the point and
  reports an error of 0), so ``"sim3"`` raises then.
* RPE: for each pair ``(i, i + delta)`` the error of the estimated relative
  motion, ``E = inv(inv(ref_i) ref_j) (inv(est_i) est_j)``; its translation
  norm and rotation angle. The summary ratios are the summed errors over the
  summed reference distance travelled by the ``delta``-frame steps:
  ``trans_pct = 100 * Σ |t(E)| / Σ |t_ref|`` and
  ``rot_deg_per_m = Σ angle(E) / Σ |t_ref|``. The ratios have the units of the
  KITTI odometry benchmark's but are not its figures: that averages the ratios
  of path segments 100-800 m long.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from tcstereo_cli.geometry.pose import relative_pose, rotation_angle_deg

__all__ = ["absolute_trajectory_error", "centres_coincide", "relative_pose_error", "umeyama_alignment"]

#: camera centres whose RMS distance from their mean is at most this (metres) coincide
COINCIDE_M = 1e-9


def _check_trajectories(est: np.ndarray, ref: np.ndarray, min_len: int) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(est, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    for name, T in (("est", est), ("ref", ref)):
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"{name}: expected shape [N, 4, 4], got {list(T.shape)}")
        if not np.isfinite(T).all():
            raise ValueError(f"{name}: poses must be finite")
    if est.shape[0] != ref.shape[0]:
        raise ValueError(f"est and ref must hold the same number of poses, got {est.shape[0]} and {ref.shape[0]}")
    if est.shape[0] < min_len:
        raise ValueError(f"need at least {min_len} poses, got {est.shape[0]}")
    return est, ref


def centres_coincide(T_world_cam: np.ndarray) -> bool:
    """Whether the camera centres of ``[N, 4, 4]`` camera-to-world poses all coincide: their RMS
    distance from their mean is at most :data:`COINCIDE_M` (a nanometre; a camera that turns in
    place or stands still, poses written with the same position)."""
    p = np.asarray(T_world_cam, dtype=np.float64)[:, :3, 3]
    return bool(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))) <= COINCIDE_M)


def umeyama_alignment(
    src: np.ndarray, dst: np.ndarray, with_scale: bool
) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``(s, R, t)`` minimising ``Σ |dst_i - (s R src_i + t)|²`` (Umeyama 1991).

    Args:
        src, dst: ``[N, 3]`` matched points, metres (``N >= 2``).
        with_scale: estimate ``s`` (similarity); else ``s = 1`` (rigid).
    Returns:
        ``(s float, R [3, 3] float64 proper rotation, t [3] float64)``.
    Raises:
        ValueError: wrong shapes, or (with scale) all ``src`` points coincide.

    Example:
        >>> src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
        >>> s, R, t = umeyama_alignment(src, 2 * src + [1, 2, 3], with_scale=True)
        >>> round(s, 6), t.round(6).tolist()
        (2.0, [1.0, 2.0, 3.0])
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != dst.shape:
        raise ValueError(f"umeyama_alignment: expected two [N, 3] arrays, got {list(src.shape)} and {list(dst.shape)}")
    if src.shape[0] < 2:
        raise ValueError(f"umeyama_alignment: need at least 2 points, got {src.shape[0]}")
    mu_src = src.mean(axis=0)
    mu_dst = dst.mean(axis=0)
    a = src - mu_src
    b = dst - mu_dst
    cov = b.T @ a / src.shape[0]  # [3, 3] cross-covariance dst x src
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0  # the closest proper rotation, not a reflection
    R = U @ S @ Vt
    if with_scale:
        var_src = float((a**2).sum(axis=1).mean())
        if var_src <= 1e-24:
            raise ValueError("umeyama_alignment: all source points coincide, the scale is undefined")
        s = float(np.trace(np.diag(D) @ S) / var_src)
    else:
        s = 1.0
    t = mu_dst - s * R @ mu_src
    return s, R, t


def absolute_trajectory_error(
    est: np.ndarray,
    ref: np.ndarray,
    align: Literal["se3", "sim3", "none"] = "se3",
) -> dict[str, float]:
    """Absolute trajectory error of camera centres after aligning ``est`` to ``ref``.

    Args:
        est, ref: ``[N, 4, 4]`` camera-to-world poses, matched by index (``N >= 2``).
        align: ``"sim3"`` (rotation, translation and scale), ``"se3"`` (rigid) or
            ``"none"``.
    Returns:
        ``{"rmse", "mean", "median", "max" (metres), "scale" (applied to est), "n"}``.
    Raises:
        ValueError: wrong shapes or ``align``; or ``align="sim3"`` where the camera centres of
            ``ref`` or ``est`` all coincide (:func:`centres_coincide`): Sim3 ATE is undefined.
    """
    if align not in ("se3", "sim3", "none"):
        raise ValueError(f"absolute_trajectory_error: align must be 'se3', 'sim3' or 'none', got {align!r}")
    est, ref = _check_trajectories(est, ref, 2)
    if align == "sim3":
        still = [name for name, T in (("reference", ref), ("estimate", est)) if centres_coincide(T)]
        if still:
            raise ValueError(f"absolute_trajectory_error: the camera centres of the {' and the '.join(still)} all "
                             "coincide, so no scale relates the two: Sim3 ATE is undefined")
    p_est = est[:, :3, 3]
    p_ref = ref[:, :3, 3]
    if align == "none":
        s, R, t = 1.0, np.eye(3), np.zeros(3)
    else:
        s, R, t = umeyama_alignment(p_est, p_ref, with_scale=align == "sim3")
    err = np.linalg.norm(p_est @ (s * R).T + t - p_ref, axis=1)
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mean": float(err.mean()),
        "median": float(np.median(err)),
        "max": float(err.max()),
        "scale": float(s),
        "n": int(err.size),
    }


def relative_pose_error(est: np.ndarray, ref: np.ndarray, delta: int = 1) -> dict[str, object]:
    """Relative pose error over pairs ``(i, i + delta)``, KITTI-style ratios per metre travelled.

    Args:
        est, ref: ``[N, 4, 4]`` camera-to-world poses, matched by index (``N > delta``).
        delta: frame step of each pair (``>= 1``).
    Returns:
        ``{"trans_pct" (%), "rot_deg_per_m" (deg/m), "trans_mean_m", "trans_rmse_m",
        "rot_mean_deg", "distance_m" (Σ reference step lengths), "n_pairs",
        "per_pair": {"index", "trans_err_m", "rot_err_deg", "dist_m", "trans_pct"}}``;
        the ratios are NaN when the reference does not move (its centres coincide,
        :func:`centres_coincide`: the steps that rounding leaves, 1e-16 m, are no distance),
        a pair's ``trans_pct`` where its step is at most :data:`COINCIDE_M`.
    """
    if not isinstance(delta, (int, np.integer)) or delta < 1:
        raise ValueError(f"relative_pose_error: delta must be an integer >= 1, got {delta!r}")
    est, ref = _check_trajectories(est, ref, delta + 1)
    rel_ref = relative_pose(ref[delta:], ref[:-delta])  # [M, 4, 4] motion i -> i+delta
    rel_est = relative_pose(est[delta:], est[:-delta])
    E = relative_pose(rel_est, rel_ref)
    t_err = np.linalg.norm(E[:, :3, 3], axis=1)
    r_err = rotation_angle_deg(E[:, :3, :3])
    dist = np.linalg.norm(rel_ref[:, :3, 3], axis=1)
    total = float(dist.sum())
    moves = total > COINCIDE_M and not centres_coincide(ref)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = np.where(dist > COINCIDE_M, 100.0 * t_err / dist, np.nan)
    return {
        "trans_pct": 100.0 * float(t_err.sum()) / total if moves else float("nan"),
        "rot_deg_per_m": float(r_err.sum()) / total if moves else float("nan"),
        "trans_mean_m": float(t_err.mean()),
        "trans_rmse_m": float(np.sqrt(np.mean(t_err**2))),
        "rot_mean_deg": float(r_err.mean()),
        "distance_m": total,
        "n_pairs": int(t_err.size),
        "per_pair": {
            "index": list(range(t_err.size)),
            "trans_err_m": t_err.tolist(),
            "rot_err_deg": r_err.tolist(),
            "dist_m": dist.tolist(),
            "trans_pct": pct.tolist(),
        },
    }
