"""geometry/pose.py: quaternions, inverse, relative pose, rotation angle, point transforms, validation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tcstereo_cli.errors import InputError
from tcstereo_cli.geometry.pose import (
    check_pose,
    invert_pose,
    make_pose,
    matrix_to_quat,
    quat_to_matrix,
    relative_pose,
    rotation_angle_deg,
    transform_points,
)

S = np.sqrt(0.5)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x -> y, y -> -x


def test_quat_to_matrix_90_degrees_about_z():
    np.testing.assert_allclose(quat_to_matrix(np.array([0.0, 0.0, S, S])), RZ90, atol=1e-15)
    # non-unit input is normalised
    np.testing.assert_allclose(quat_to_matrix(np.array([0.0, 0.0, 2.0, 2.0])), RZ90, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(np.array([0.0, 0.0, 0.0, 1.0])), np.eye(3))


def test_matrix_to_quat_scalar_last_non_negative_w():
    np.testing.assert_allclose(matrix_to_quat(RZ90), [0.0, 0.0, S, S], atol=1e-15)
    # 180 degrees about x: q = (1, 0, 0, 0)
    np.testing.assert_allclose(matrix_to_quat(np.diag([1.0, -1.0, -1.0])), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    q = Rotation.from_euler("xyz", [0.3, -2.0, 2.9]).as_quat()
    out = matrix_to_quat(quat_to_matrix(-q if q[3] > 0 else q))
    assert out[3] >= 0
    np.testing.assert_allclose(out, q if q[3] >= 0 else -q, atol=1e-12)


def test_quat_shape_and_zero_rejected():
    with pytest.raises(ValueError, match=r"\[4\].*\[3\]"):
        quat_to_matrix(np.zeros(3))
    with pytest.raises(ValueError, match="non-zero"):
        quat_to_matrix(np.zeros(4))
    with pytest.raises(ValueError, match=r"\[3, 3\]"):
        matrix_to_quat(np.eye(4))


def test_invert_pose_closed_form_hand_case():
    T = make_pose(RZ90, np.array([1.0, 2.0, 3.0]))
    inv = invert_pose(T)
    # R^T = [[0,1,0],[-1,0,0],[0,0,1]]; -R^T t = -(2, -1, 3) = (-2, 1, -3)
    expected = np.array([[0.0, 1.0, 0.0, -2.0], [-1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, -3.0], [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(inv, expected)
    np.testing.assert_allclose(inv @ T, np.eye(4), atol=1e-15)


def test_invert_batched_matches_numpy_inverse():
    rng = np.random.default_rng(3)
    Rs = Rotation.random(5, random_state=4).as_matrix()
    T = np.stack([make_pose(R, rng.normal(size=3)) for R in Rs])
    np.testing.assert_allclose(invert_pose(T), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(invert_pose(T[2]), np.linalg.inv(T[2]), atol=1e-12)
    with pytest.raises(ValueError, match=r"\[3, 4\]"):
        invert_pose(np.zeros((3, 4)))


def test_relative_pose_hand_composed():
    # Camera a at the origin, camera b 1 m along world +x, both unrotated.
    # A point at a's origin is at x = -1 in b's frame.
    T_world_a = np.eye(4)
    T_world_b = make_pose(np.eye(3), np.array([1.0, 0.0, 0.0]))
    T_b_a = relative_pose(T_world_a, T_world_b)
    np.testing.assert_allclose(transform_points(T_b_a, np.zeros(3)), [-1.0, 0.0, 0.0])
    # b additionally rotated 90 degrees about z: world +x offset appears along b's -y axis
    # (b's x axis is world y, b's y axis is world -x).
    T_world_b = make_pose(RZ90, np.array([1.0, 0.0, 0.0]))
    T_b_a = relative_pose(T_world_a, T_world_b)
    p_a = np.array([3.0, 0.0, 5.0])  # world (3, 0, 5) -> relative to b: (2, 0, 5) -> in b: (0, -2, 5)
    np.testing.assert_allclose(transform_points(T_b_a, p_a), [0.0, -2.0, 5.0], atol=1e-15)


def test_relative_pose_consistent_with_world_points():
    Ra, Rb = Rotation.random(2, random_state=7).as_matrix()
    T_world_a = make_pose(Ra, np.array([0.5, -1.0, 2.0]))
    T_world_b = make_pose(Rb, np.array([-0.3, 0.2, 1.0]))
    p_a = np.array([[0.1, 0.2, 3.0], [1.0, -1.0, 4.0]])
    p_world = transform_points(T_world_a, p_a)
    expected = transform_points(np.linalg.inv(T_world_b), p_world)
    np.testing.assert_allclose(transform_points(relative_pose(T_world_a, T_world_b), p_a), expected, atol=1e-12)


def test_transform_points_shapes():
    T = make_pose(RZ90, np.array([0.0, 0.0, 1.0]))
    grid = np.zeros((2, 3, 3))
    grid[..., 0] = 1.0
    out = transform_points(T, grid)
    assert out.shape == (2, 3, 3)
    np.testing.assert_allclose(out[1, 2], [0.0, 1.0, 1.0], atol=1e-15)
    Tb = np.stack([np.eye(4), T])
    pts = np.ones((2, 4, 3))
    outb = transform_points(Tb, pts)
    np.testing.assert_allclose(outb[0], pts[0])
    np.testing.assert_allclose(outb[1, 0], [-1.0, 1.0, 2.0], atol=1e-15)
    with pytest.raises(ValueError, match=r"\[N, P, 3\]"):
        transform_points(Tb, np.ones((3, 4, 3)))
    with pytest.raises(ValueError, match=r"\[2\]"):
        transform_points(T, np.ones(2))


def test_check_pose_accepts_valid_and_rejects_bad():
    check_pose(make_pose(RZ90, np.array([1.0, 2.0, 3.0])), "ok")
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(InputError, match=r"^poses.txt line 3: pose contains NaN"):
        check_pose(bad, "poses.txt line 3")
    with pytest.raises(InputError, match="not orthonormal"):
        check_pose(make_pose(np.diag([1.0, 1.0, 1.01]), np.zeros(3)), "p")
    with pytest.raises(InputError, match="determinant -1"):
        check_pose(make_pose(np.diag([1.0, 1.0, -1.0]), np.zeros(3)), "p")
    row = np.eye(4)
    row[3, 0] = 0.5
    with pytest.raises(InputError, match="last row"):
        check_pose(row, "p")
    with pytest.raises(InputError, match="4x4"):
        check_pose(np.eye(3), "p")
    # within tolerance passes
    check_pose(make_pose(np.diag([1.0, 1.0, 1.0 + 1e-6]), np.zeros(3)), "p")


def test_rotation_angle_deg_by_hand():
    """30 deg about (1, 1, 1) / sqrt(3) by Rodrigues' formula, R = c I + s [k]x + (1 - c) k k^T;
    1e-6 rad about z, where the arccos of the trace was 4.4e-5 of the angle off; a [2, 2] batch."""
    k = np.ones(3) / np.sqrt(3.0)
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R30 = c * np.eye(3) + s * K + (1.0 - c) * np.outer(k, k)
    angle = rotation_angle_deg(R30)
    assert isinstance(angle, float) and angle == pytest.approx(30.0, abs=1e-12)
    a = 1e-6
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    assert rotation_angle_deg(Rz) == pytest.approx(np.degrees(a), rel=1e-9)
    batch = np.stack([np.eye(3), RZ90, np.diag([1.0, -1.0, -1.0]), R30]).reshape(2, 2, 3, 3)
    out = rotation_angle_deg(batch)
    assert isinstance(out, np.ndarray) and out.shape == (2, 2)
    np.testing.assert_allclose(out, [[0.0, 90.0], [180.0, 30.0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"\[\.\.\., 3, 3\]"):
        rotation_angle_deg(np.eye(4))
