"""Frame helpers: rotations, Euler angles, quaternion orders."""

import numpy as np

from icarus.state import (
    body_to_world,
    euler_to_quat,
    quat_to_euler,
    quat_to_rotmat,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    world_to_body,
)


def random_quats(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def reference_rotmat(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def test_rotmat_matches_the_textbook_formula_and_is_orthonormal():
    q = random_quats(50)
    r = quat_to_rotmat(q)
    for qi, ri in zip(q, r, strict=True):
        np.testing.assert_allclose(ri, reference_rotmat(qi), atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", r, r), np.tile(np.eye(3), (50, 1, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)


def test_yaw_90_left_maps_body_x_to_world_y():
    q = euler_to_quat(np.array([[0.0, 0.0, np.pi / 2]]))
    r = quat_to_rotmat(q)
    np.testing.assert_allclose(body_to_world(r, np.array([[1.0, 0, 0]])), [[0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(world_to_body(r, np.array([[3.0, 0, 0]])), [[0, -3, 0]],
                               atol=1e-12)


def test_euler_round_trip():
    rpy = np.random.default_rng(1).uniform([-3, -1.5, -3], [3, 1.5, 3], size=(100, 3))
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(rpy)), rpy, atol=1e-9)


def test_quaternion_order_conversions():
    q = random_quats(5)
    np.testing.assert_array_equal(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(q)), q)
    assert quat_wxyz_to_xyzw(np.array([1.0, 2, 3, 4])).tolist() == [2, 3, 4, 1]
