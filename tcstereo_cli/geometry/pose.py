"""Rigid camera poses: quaternions, inverse, relative motion, validation.

One convention in the whole code base: a pose is ``T_world_cam``, a 4x4
float64 matrix mapping points from the camera frame to the world frame
(``p_world = T_world_cam @ p_cam``), the form TUM and KITTI files hold.
The network takes the motion between two frames, ``T_cur_prev``; it is made from two such
poses in one place, :meth:`tcstereo_cli.model.predictor.Predictor.step`.

Quaternions are ``[qx, qy, qz, qw]`` (scalar last, as in TUM files).
Rotation maths is delegated to :class:`scipy.spatial.transform.Rotation`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from tcstereo_cli.errors import InputError

__all__ = [
    "POSE_TOL",
    "check_pose",
    "invert_pose",
    "make_pose",
    "matrix_to_quat",
    "nearest_rotation",
    "quat_to_matrix",
    "relative_pose",
    "rotation_angle_deg",
    "transform_points",
]


def _require_shape(name: str, a: np.ndarray, tail: tuple[int, ...]) -> None:
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail):] != tail:
        want = "[..., " + ", ".join(map(str, tail)) + "]"
        raise ValueError(f"{name}: expected shape {want}, got {list(a.shape)}")


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion.

    Args:
        q_xyzw: ``[4]`` ``(qx, qy, qz, qw)``, scalar last; normalised here.
    Returns:
        ``[3, 3]`` float64 rotation matrix.
    Raises:
        ValueError: wrong shape, or a zero / non-finite quaternion.

    Example:
        >>> s = np.sqrt(0.5)
        >>> quat_to_matrix(np.array([0, 0, s, s])).round(6)  # 90 degrees about z
        array([[ 0., -1.,  0.],
               [ 1.,  0.,  0.],
               [ 0.,  0.,  1.]])
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape != (4,):
        raise ValueError(f"quat_to_matrix: expected shape [4], got {list(q.shape)}")
    norm = float(np.linalg.norm(q))
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quat_to_matrix: quaternion must be finite and non-zero, got {q.tolist()}")
    return Rotation.from_quat(q).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[qx, qy, qz, qw]`` of a rotation matrix, with ``qw >= 0``.

    Args:
        R: ``[3, 3]`` rotation matrix.
    Returns:
        ``[4]`` float64, scalar last. ``q`` and ``-q`` are the same rotation; the
        one with a non-negative scalar part is returned so output is deterministic.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"matrix_to_quat: expected shape [3, 3], got {list(R.shape)}")
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0 else q


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The 4x4 rigid transform ``[[R, t], [0, 0, 0, 1]]``.

    Args:
        R: ``[3, 3]`` rotation; t: ``[3]`` translation (metres).
    Returns:
        ``[4, 4]`` float64.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"make_pose: expected R [3, 3] and t [3], got {list(R.shape)} and {list(t.shape)}")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform in closed form: ``[[R^T, -R^T t], [0, 1]]``.

    Args:
        T: ``[..., 4, 4]`` rigid transform(s).
    Returns:
        ``[..., 4, 4]`` float64.
    """
    T = np.asarray(T, dtype=np.float64)
    _require_shape("invert_pose", T, (4, 4))
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def relative_pose(T_world_a: np.ndarray, T_world_b: np.ndarray) -> np.ndarray:
    """Motion from camera ``a`` to camera ``b``: ``T_b_a = inv(T_world_b) @ T_world_a``.

    ``T_b_a`` maps a point expressed in camera ``a``'s frame to camera ``b``'s frame.

    Args:
        T_world_a, T_world_b: ``[..., 4, 4]`` camera-to-world poses.
    Returns:
        ``[..., 4, 4]`` float64 ``T_b_a``.
    """
    return invert_pose(T_world_b) @ np.asarray(T_world_a, dtype=np.float64)


def rotation_angle_deg(R: np.ndarray) -> float | np.ndarray:
    """Angle of rotation matrices in degrees, in ``[0, 180]``.

    ``atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2)``: the sine and cosine of the angle, so the
    angle keeps full precision near 0 (and near 180), where the arccos of the trace loses it.

    Args:
        R: ``[3, 3]`` or ``[..., 3, 3]`` rotation matrix(es).
    Returns:
        a float for ``[3, 3]``, else ``[...]`` float64 degrees.
    """
    R = np.asarray(R, dtype=np.float64)
    _require_shape("rotation_angle_deg", R, (3, 3))
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin = 0.5 * np.linalg.norm(skew, axis=-1)
    cos = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    angle = np.degrees(np.arctan2(sin, cos))
    return float(angle) if R.ndim == 2 else angle


def transform_points(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply rigid transform(s) to 3-D points: ``R p + t``.

    Args:
        T: ``[4, 4]`` (applied to every point), or ``[N, 4, 4]`` with ``pts``
            ``[N, P, 3]`` (one transform per batch element).
        pts: ``[..., 3]`` points, metres.
    Returns:
        float64 points, the shape of ``pts``.
    """
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(pts, dtype=np.float64)
    _require_shape("transform_points (T)", T, (4, 4))
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"transform_points: expected points [..., 3], got {list(p.shape)}")
    if T.ndim == 2:
        return p @ T[:3, :3].T + T[:3, 3]
    if T.ndim != 3 or p.ndim != 3 or p.shape[0] != T.shape[0]:
        raise ValueError(
            f"transform_points: batched T [N, 4, 4] needs points [N, P, 3], got {list(T.shape)} and {list(p.shape)}"
        )
    return p @ np.swapaxes(T[:, :3, :3], -1, -2) + T[:, None, :3, 3]


def nearest_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation nearest ``R`` ``[3, 3]`` (Frobenius norm; from its SVD ``U S V^T``, ``U V^T``):
    a matrix read from a file with few decimals, made orthonormal. ``R`` must be near a rotation
    (``det > 0``)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    return U @ Vt


#: how far from rigid a pose :func:`check_pose` takes: ``max |R^T R - I|`` and the last row's error
POSE_TOL = 1e-4


def check_pose(T: np.ndarray, where: str, tol: float = POSE_TOL) -> None:
    """Raise :class:`InputError` unless ``T`` is a finite proper rigid transform.

    Checks: shape ``[4, 4]``; all entries finite; last row ``[0, 0, 0, 1]``;
    rotation orthonormal (``max |R^T R - I| <= tol``); ``det R > 0`` (no reflection).

    Args:
        T: the pose to check.
        where: prefix of the error message, e.g. ``"poses.txt line 7"``.
        tol: tolerance of the orthonormality and last-row checks.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(f"{where}: pose must be 4x4, got shape {list(T.shape)}")
    if not np.all(np.isfinite(T)):
        raise InputError(f"{where}: pose contains NaN or infinite values")
    if np.max(np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0]))) > tol:
        raise InputError(f"{where}: last row of the pose must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    err = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err > tol:
        raise InputError(f"{where}: rotation is not orthonormal (max |R^T R - I| = {err:.3g} > {tol:g})")
    det = float(np.linalg.det(R))
    if det < 0:
        raise InputError(f"{where}: rotation has determinant {det:.3g} (a reflection, not a rotation)")
