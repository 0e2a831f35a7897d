r"""Quaternion math, in MuJoCo's convention: ``q = (w, x, y, z)``, scalar first, unit norm for rotations.

A unit quaternion :math:`q = (\cos\frac\theta2, \sin\frac\theta2\,\hat a)` is the rotation by :math:`\theta`
about the unit axis :math:`\hat a`; :math:`q` and :math:`-q` are the same rotation. Products are Hamilton's,
so :math:`R(a \otimes b) = R(a) R(b)`: ``a * b`` applies ``b`` first, then ``a``, to vectors (equivalently,
``b`` is a rotation expressed in the frame that ``a`` rotates into, as MuJoCo's ``mju_mulQuat``).

Every function but :func:`euler_xyz_to_quat` is batched: the quaternion is the last axis, any leading axes
broadcast (one quaternion ``(4,)`` gives one answer of the unbatched shape).

:func:`quat_multiply` and :func:`quat_to_matrix` evaluate their formulas from the 16 pairwise products of the
components (one outer product), picked with fixed index tables: a handful of array operations per call, whatever
the batch, instead of one per term (the environment calls them on 32 to 64 quaternions per step, where the cost
of an array operation is its call, not its arithmetic). The results are the formulas' bit for bit: each entry
adds the same products in the same order, ``a - b`` being ``a + (-1) b`` exactly in floating point, in the
inputs' own precision (float32 quaternions give float32 answers, as the formulas evaluated directly do).
"""

from __future__ import annotations

import math

import numpy as np

_W, _X, _Y, _Z = range(4)
_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


def _pair(i: int, j: int) -> int:
    """Index of the product ``q_i p_j`` in a flattened outer product of two quaternions."""
    return 4 * i + j


#: quat_multiply: per component (columns), its four products a_i b_j (rows, in summation order) and their signs
_PRODUCT_TABLE = (
    ((_W, _W, 1), (_X, _X, -1), (_Y, _Y, -1), (_Z, _Z, -1)),
    ((_W, _X, 1), (_X, _W, 1), (_Y, _Z, 1), (_Z, _Y, -1)),
    ((_W, _Y, 1), (_X, _Z, -1), (_Y, _W, 1), (_Z, _X, 1)),
    ((_W, _Z, 1), (_X, _Y, 1), (_Y, _X, -1), (_Z, _W, 1)),
)
_PRODUCT_TERMS = np.array([[_pair(i, j) for i, j, _ in component] for component in _PRODUCT_TABLE]).T
_PRODUCT_SIGNS = np.array([[sign for _, _, sign in component] for component in _PRODUCT_TABLE], dtype=float).T
#: quat_to_matrix: entry (row-major) = offset + scale (first + sign * second), e.g. R_00 = 1 - 2 (y y + z z)
_MATRIX_TABLE = (
    (1, (_Y, _Y), 1, (_Z, _Z)), (0, (_X, _Y), -1, (_W, _Z)), (0, (_X, _Z), 1, (_W, _Y)),
    (0, (_X, _Y), 1, (_W, _Z)), (1, (_X, _X), 1, (_Z, _Z)), (0, (_Y, _Z), -1, (_W, _X)),
    (0, (_X, _Z), -1, (_W, _Y)), (0, (_Y, _Z), 1, (_W, _X)), (1, (_X, _X), 1, (_Y, _Y)),
)
_MATRIX_OFFSET = np.array([float(diagonal) for diagonal, _, _, _ in _MATRIX_TABLE])
_MATRIX_SCALE = np.where(_MATRIX_OFFSET == 1.0, -2.0, 2.0)
_MATRIX_FIRST = np.array([_pair(*first) for _, first, _, _ in _MATRIX_TABLE])
_MATRIX_SIGNS = np.array([float(sign) for _, _, sign, _ in _MATRIX_TABLE])
_MATRIX_SECOND = np.array([_pair(*second) for _, _, _, second in _MATRIX_TABLE])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    r"""Conjugates :math:`q^* = (w, -x, -y, -z)` of quaternions (..., 4), as a new float array.

    For a unit quaternion the conjugate is the inverse rotation: :math:`q \otimes q^* = (1, 0, 0, 0)`.
    """
    return np.asarray(q, dtype=float) * _CONJUGATE


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    r"""Hamilton products :math:`a \otimes b` of quaternions (..., 4), leading axes broadcast.

    With :math:`a = (a_w, \vec a)` and :math:`b = (b_w, \vec b)`:
    :math:`a \otimes b = (a_w b_w - \vec a \cdot \vec b,\ a_w \vec b + b_w \vec a + \vec a \times \vec b)`, i.e.

    .. math::

        (a \otimes b)_w = a_w b_w - a_x b_x - a_y b_y - a_z b_z, \quad
        (a \otimes b)_x = a_w b_x + a_x b_w + a_y b_z - a_z b_y,

        (a \otimes b)_y = a_w b_y - a_x b_z + a_y b_w + a_z b_x, \quad
        (a \otimes b)_z = a_w b_z + a_x b_y - a_y b_x + a_z b_w,

    each summed left to right from the products :math:`a_i b_j` (module doc).
    """
    products = np.asarray(a)[..., :, None] * np.asarray(b)[..., None, :]  # (..., 4, 4), leading axes broadcast
    products = products.reshape(*products.shape[:-2], 16)
    terms = products[..., _PRODUCT_TERMS] * _PRODUCT_SIGNS.astype(products.dtype)  # (..., 4 terms, 4 components)
    return terms[..., 0, :] + terms[..., 1, :] + terms[..., 2, :] + terms[..., 3, :]


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    r"""Rotation matrices (..., 3, 3) of unit quaternions (..., 4) (MuJoCo's ``mju_quat2Mat``).

    .. math::

        R(q) = \begin{pmatrix}
            1 - 2(y^2 + z^2) & 2(xy - wz) & 2(xz + wy) \\
            2(xy + wz) & 1 - 2(x^2 + z^2) & 2(yz - wx) \\
            2(xz - wy) & 2(yz + wx) & 1 - 2(x^2 + y^2)
        \end{pmatrix}

    so that :math:`R(q) v` is :math:`q \otimes (0, v) \otimes q^*`; the columns are the rotated frame's axes.
    The quaternion is not normalized here: give unit quaternions.
    """
    q = np.asarray(q)
    products = (q[..., :, None] * q[..., None, :]).reshape(*q.shape[:-1], 16)
    offset, scale, signs = (table.astype(products.dtype) for table in (_MATRIX_OFFSET, _MATRIX_SCALE, _MATRIX_SIGNS))
    entries = offset + scale * (products[..., _MATRIX_FIRST] + signs * products[..., _MATRIX_SECOND])
    return entries.reshape(*q.shape[:-1], 3, 3)


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    r"""Quaternions (..., 4) of rotations by ``yaw`` (...) about z: :math:`(\cos\frac\psi2, 0, 0, \sin\frac\psi2)`."""
    yaw = np.asarray(yaw, dtype=float)
    zeros = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zeros, zeros, np.sin(yaw / 2)], axis=-1)


def euler_xyz_to_quat(euler: np.ndarray) -> np.ndarray:
    r"""Quaternion (4,) of one triple (3,) of intrinsic x-y-z Euler angles (rad), MuJoCo's ``eulerseq="xyz"``.

    :math:`q = q_x(r_x) \otimes q_y(r_y) \otimes q_z(r_z)`, :math:`q_k(\theta) = (\cos\frac\theta2, \sin\frac\theta2
    \hat e_k)`: rotate about x, then about the new y, then about the newest z (the same rotation as extrinsic
    z-y-x about the fixed axes). Not batched: the object catalog converts one piece's angles at a time.
    """

    def axis_quat(axis: int, angle: float) -> np.ndarray:
        q = np.zeros(4)
        q[0] = math.cos(angle / 2)
        q[1 + axis] = math.sin(angle / 2)
        return q

    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in enumerate(euler):
        q = quat_multiply(q, axis_quat(axis, float(angle)))
    return q
