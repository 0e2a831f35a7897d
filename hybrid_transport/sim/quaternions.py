r"""Quaternion math, in MuJoCo's convention: ``q = (w, x, y, z)``, scalar first, unit norm for rotations.

A unit quaternion :math:`q = (\cos\frac\theta2, \sin\frac\theta2\,\hat a)` is the rotation by :math:`\theta`
about the unit axis :math:`\hat a`; :math:`q` and :math:`-q` are the same rotation. Products are Hamilton's,
so :math:`R(a \otimes b) = R(a) R(b)`: ``a * b`` applies ``b`` first, then ``a``, to vectors (equivalently,
``b`` is a rotation expressed in the frame that ``a`` rotates into, as MuJoCo's ``mju_mulQuat``).

Every function but :func:`euler_xyz_to_quat` is batched: the quaternion is the last axis, any leading axes
broadcast (one quaternion ``(4,)`` gives one answer of the unbatched shape).
"""

from __future__ import annotations

import math

import numpy as np


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    r"""Conjugates :math:`q^* = (w, -x, -y, -z)` of quaternions (..., 4), as a new float array.

    For a unit quaternion the conjugate is the inverse rotation: :math:`q \otimes q^* = (1, 0, 0, 0)`.
    """
    out = np.array(q, dtype=float, copy=True)
    out[..., 1:] *= -1
    return out


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    r"""Hamilton products :math:`a \otimes b` of quaternions (..., 4), leading axes broadcast.

    With :math:`a = (a_w, \vec a)` and :math:`b = (b_w, \vec b)`:
    :math:`a \otimes b = (a_w b_w - \vec a \cdot \vec b,\ a_w \vec b + b_w \vec a + \vec a \times \vec b)`.
    """
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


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
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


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
