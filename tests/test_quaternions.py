"""Quaternion math (w, x, y, z): known answers, and agreement with MuJoCo and SciPy."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hybrid_transport.sim.quaternions import (
    euler_xyz_to_quat,
    quat_conjugate,
    quat_multiply,
    quat_to_matrix,
    yaw_quat,
)

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _random_unit_quats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    quat = rng.standard_normal((*shape, 4))
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def test_two_quarter_turns_about_z_make_a_half_turn():
    quarter = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    np.testing.assert_allclose(quat_multiply(quarter, quarter), [0.0, 0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(quarter) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(quarter, quarter)), np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


def test_unit_basis_products_follow_hamilton():
    one, i, j, k = np.eye(4)
    np.testing.assert_array_equal(quat_multiply(i, j), k)
    np.testing.assert_array_equal(quat_multiply(j, i), -k)
    np.testing.assert_array_equal(quat_multiply(j, k), i)
    np.testing.assert_array_equal(quat_multiply(k, i), j)
    for unit in (i, j, k):
        np.testing.assert_array_equal(quat_multiply(unit, unit), -one)


def test_a_quaternion_times_its_conjugate_is_the_identity():
    quat = _random_unit_quats(np.random.default_rng(0), (5, 3))
    np.testing.assert_allclose(quat_multiply(quat, quat_conjugate(quat)), np.broadcast_to(IDENTITY, quat.shape),
                               atol=1e-15)
    np.testing.assert_allclose(quat_multiply(quat_conjugate(quat), quat), np.broadcast_to(IDENTITY, quat.shape),
                               atol=1e-15)


def test_conjugate_returns_a_new_float_array():
    quat = np.array([1, 2, 3, 4])
    conjugate = quat_conjugate(quat)
    np.testing.assert_array_equal(conjugate, [1.0, -2.0, -3.0, -4.0])
    assert conjugate.dtype == float
    np.testing.assert_array_equal(quat, [1, 2, 3, 4])


def test_quat_to_matrix_agrees_with_mujoco_on_random_unit_quaternions():
    quat = _random_unit_quats(np.random.default_rng(1), (64,))
    batched = quat_to_matrix(quat)
    assert batched.shape == (64, 3, 3)
    for q, matrix in zip(quat, batched):
        expected = np.zeros(9)
        mujoco.mju_quat2Mat(expected, q)
        np.testing.assert_allclose(matrix, expected.reshape(3, 3), atol=1e-14)
        np.testing.assert_array_equal(quat_to_matrix(q), matrix)


def test_quat_multiply_agrees_with_mujoco_and_composes_rotations():
    rng = np.random.default_rng(2)
    a, b = _random_unit_quats(rng, (32,)), _random_unit_quats(rng, (32,))
    product = quat_multiply(a, b)
    for qa, qb, qab in zip(a, b, product):
        expected = np.zeros(4)
        mujoco.mju_mulQuat(expected, qa, qb)
        np.testing.assert_allclose(qab, expected, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(product), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-14)


def test_batched_product_broadcasts_leading_axes():
    rng = np.random.default_rng(3)
    a, b = _random_unit_quats(rng, (4, 1)), _random_unit_quats(rng, (1, 5))
    product = quat_multiply(a, b)
    assert product.shape == (4, 5, 4)
    for m in range(4):
        for n in range(5):
            np.testing.assert_array_equal(product[m, n], quat_multiply(a[m, 0], b[0, n]))


def test_yaw_quat_is_the_rotation_about_z():
    yaw = np.array([[0.0, 0.3], [-2.0, math.pi]])
    quat = yaw_quat(yaw)
    assert quat.shape == (2, 2, 4)
    expected = Rotation.from_euler("z", yaw.reshape(-1, 1)).as_matrix().reshape(2, 2, 3, 3)
    np.testing.assert_allclose(quat_to_matrix(quat), expected, atol=1e-15)
    np.testing.assert_array_equal(yaw_quat(0.0), IDENTITY)


@pytest.mark.parametrize("seed", range(8))
def test_euler_xyz_is_intrinsic_x_then_y_then_z(seed):
    euler = np.random.default_rng(seed).uniform(-math.pi, math.pi, 3)
    quat = euler_xyz_to_quat(euler)
    # SciPy: upper case is intrinsic (rotating axes); MuJoCo: lower case is.
    expected = Rotation.from_euler("XYZ", euler).as_quat(scalar_first=True)
    np.testing.assert_allclose(quat * np.sign(quat[0] * expected[0]), expected, atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(quat), Rotation.from_euler("XYZ", euler).as_matrix(), atol=1e-14)
    mujoco_quat = np.zeros(4)
    mujoco.mju_euler2Quat(mujoco_quat, euler, "xyz")
    np.testing.assert_allclose(quat, mujoco_quat, atol=1e-15)


def test_euler_xyz_of_zero_is_the_identity_and_single_axes_are_half_angles():
    np.testing.assert_array_equal(euler_xyz_to_quat(np.zeros(3)), IDENTITY)
    np.testing.assert_allclose(euler_xyz_to_quat([0.0, math.pi / 2, 0.0]),
                               [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0], atol=1e-16)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_batched_forms_are_the_component_formulas_bit_for_bit(dtype):
    """quat_multiply and quat_to_matrix gather their terms from one outer product; each entry must be the
    docstring's formula evaluated term by term, left to right, in the inputs' precision."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal((64, 4)).astype(dtype)
    b = rng.standard_normal((64, 4)).astype(dtype)
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    product = np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)
    w, x, y, z = a.T
    matrix = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(64, 3, 3)
    assert quat_multiply(a, b).dtype == dtype and quat_to_matrix(a).dtype == dtype
    np.testing.assert_array_equal(quat_multiply(a, b), product)
    np.testing.assert_array_equal(quat_to_matrix(a), matrix)
    np.testing.assert_array_equal(quat_multiply(a[:, None], b[None, :3]), np.stack(
        [quat_multiply(a, np.broadcast_to(b[k], a.shape)) for k in range(3)], axis=1))
