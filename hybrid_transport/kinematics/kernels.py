r"""Compiled kernels (numba) of the safety filter's per-step work: one call filters a whole batch.

The numpy path of :mod:`.safety_filter` and :mod:`.batch_kinematics` evaluates the same
arithmetic with array operations; for the filter's small sizes (5 commands, 8 joints, ~14
points) numpy's per-call overhead, not the arithmetic, is most of its time. These kernels run
the same algorithm row by row in compiled code:

* :func:`point_kinematics`: forward kinematics and point Jacobians of one configuration
  (the recursion and the Jacobian columns of :mod:`.batch_kinematics`, the column of a
  revolute joint ``k`` for the point ``p`` as :math:`w_k \times (p - t_k)`);
* :func:`solve_box_qp`: block principal pivoting on a box-constrained QP, the algorithm of
  :func:`.safety_filter.solve_box_qp` (same start, same pivoting rule, same iteration cap), the
  linear systems by LU with partial pivoting;
* :func:`filter_rows`: a batch of the filter's rows end to end (validation, speed-circle
  scaling, the braking-aware box, the Hessian and the table / keep-out rows, the pass-through
  test, the box QP, the polygon and row check). Rows that need the general QP (DAQP) come back
  marked :data:`PENDING_LADDER`, rows whose pivoting did not settle :data:`PENDING_BOX`, with
  their QP data in a per-row scratch array (:data:`SCRATCH_R` ... :func:`scratch_h`); the
  caller solves those in Python (they are rare: a few per thousand robot-steps).

Both paths compute the same values up to floating-point rounding (numpy's matrix products
and LAPACK's solves sum in other orders); the tests hold them to each other to 1e-9 with
identical statuses.

**Constants.** A numba call pays for every argument it unboxes, so each fixed set of
constants travels as two arrays: :func:`pack` puts named fields into one float64 array and
one int64 array, whose head is the table of offsets (``ints[0]`` the number of float fields,
then the float fields' offsets, then the int fields' offsets). The field numbers are the
module's ``TREE_*`` (a kinematic tree, :meth:`.BatchKinematics.packed`) and ``F_*`` / ``I_*``
(the filter's limits and weights) constants. Compiled code is cached next to this module
(``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Status codes written by :func:`filter_rows`: the values of :class:`.safety_filter.FilterStatus`
#: for what the kernel decides, and the two pending codes for what the caller finishes.
STATUS_OK = 0
STATUS_INVALID_REFERENCE = 4
STATUS_INVALID_STATE = 5
PENDING_BOX = -1
PENDING_LADDER = -2
#: The row's keep-out point or position targets are not finite (``strict`` calls only: the single-robot
#: call refuses them, where the batch takes such a row as "none given").
REJECTED_INPUT = -3

#: Largest float64 (what ``np.nan_to_num`` puts for an infinite offset).
_FLOAT_MAX = float(np.finfo(np.float64).max)

# Kinematic tree fields (float, then int).
TREE_R0, TREE_T0, TREE_AXIS, TREE_OFFSET = range(4)
(TREE_PARENT, TREE_REVOLUTE, TREE_R0_IDENTITY, TREE_T0_NONZERO, TREE_R_IDENTITY, TREE_V_INDEX, TREE_OWNER,
 TREE_SUPPORT) = range(8)

# Filter fields (float), after the tree's (a filter's pack holds its points' tree first): per-command bounds
# and braking parameters, weights, polygon, table, keep-out, scalars.
(F_V_LOWER, F_V_UPPER, F_A_DT, F_Q_LOWER, F_Q_UPPER, F_BRAKE_A_DT, F_BRAKE_SCALE, F_BRAKE_RETURN, F_SQRT_TWIST,
 F_JOINT_WEIGHT, F_PHASES, F_NORMAL, F_HS_MAX_ACCELERATION, F_HS_Q_LOWER, F_HS_Q_UPPER, F_HS_STOPPING,
 F_KO_AXES, F_SCALARS) = range(TREE_OFFSET + 1, TREE_OFFSET + 19)
# Entries of the F_SCALARS field.
(S_BASE_SPEED, S_GAIN_DT, S_DEFAULT_OFFSET, S_INRADIUS, S_HS_GAIN, S_HS_SHARE, S_KO_DISTANCE, S_KO_GAIN_DT,
 S_KO_SHARE, S_KO_A_DT, S_KO_SCALE, S_DT, S_TOLERANCE, S_UNBOUNDED) = range(14)
# Filter fields (int), after the tree's.
I_ARM, I_COLUMN_JOINT, I_HS_LIMITED_COMMAND, I_HS_LIMITED_JOINT, I_FLAGS = range(TREE_SUPPORT + 1, TREE_SUPPORT + 6)
# Entries of the I_FLAGS field.
G_YAW, G_ENABLED, G_HALF_SPACE, G_NUM_GUARD, G_KEEP_OUT, G_MAX_ITERATIONS = range(6)

# Per-row scratch of filter_rows (columns): reference, box, box before the acceleration window, Hessian,
# crossed flag, then the general rows G (R x 5) and their right-hand sides h (R).
SCRATCH_R, SCRATCH_LOWER, SCRATCH_UPPER, SCRATCH_LOWER0, SCRATCH_UPPER0, SCRATCH_H = 0, 5, 10, 15, 20, 25
SCRATCH_CROSSED = 50
SCRATCH_G = 51


@njit(cache=True)
def scratch_h(num_rows):
    """Column of the right-hand sides ``h`` in the scratch of a filter with ``num_rows`` general rows."""
    return SCRATCH_G + 5 * num_rows


@njit(cache=True)
def scratch_width(num_rows):
    """Columns of the per-row scratch of a filter with ``num_rows`` general rows."""
    return scratch_h(num_rows) + num_rows


def pack(floats: list, ints: list) -> tuple[np.ndarray, np.ndarray]:
    """Named fields into ``(float64 array, int64 array)``: float field ``k`` is
    ``floats_[ints_[1 + k] : ints_[2 + k]]``, int field ``k`` is ``ints_[ints_[n + 2 + k] : ints_[n + 3 + k]]``
    (``n = ints_[0]``, the number of float fields); multi-dimensional fields are flattened (C order)."""
    float_parts = [np.ascontiguousarray(f, dtype=np.float64).ravel() for f in floats]
    int_parts = [np.ascontiguousarray(i, dtype=np.int64).ravel() for i in ints]
    float_offsets = np.concatenate([[0], np.cumsum([len(p) for p in float_parts])])
    head = 1 + len(float_offsets) + len(int_parts) + 1
    int_offsets = head + np.concatenate([[0], np.cumsum([len(p) for p in int_parts])])
    packed_ints = np.concatenate([[len(float_parts)], float_offsets, int_offsets, *int_parts]).astype(np.int64)
    packed_floats = np.concatenate([np.zeros(0), *float_parts])
    return packed_floats, packed_ints


@njit(cache=True, inline="always")
def _float_field(floats, ints, k):
    return floats[ints[1 + k] : ints[2 + k]]


@njit(cache=True, inline="always")
def _int_field(ints, k):
    n = ints[0]
    return ints[ints[n + 2 + k] : ints[n + 3 + k]]


@njit(cache=True, inline="always")
def _braking_speed(gap, gain_over_dt, a_dt, scale, return_speed):
    """:func:`.limits.braking_speed` of one gap (NaN in, NaN out, as numpy's ``maximum``)."""
    if gap >= 0.0:
        if math.isfinite(a_dt):
            return a_dt * (math.sqrt(1.0 + scale * gap) - 1.0)
        return gain_over_dt * gap
    past = gain_over_dt * gap
    if past < -return_speed:
        return -return_speed
    return past


# ------------------------------------------------------------------------------ kinematics
@njit(cache=True)
def point_kinematics(q, tree_floats, tree_ints, column_joint, angular_of, positions, linear, angular, R, t):
    r"""Positions ``(P, 3)`` and Jacobian columns (linear ``(P, 3, C)``, angular ``(A, 3, C)``, world
    axes) of the tree's points at one configuration ``q`` (:mod:`.batch_kinematics`' formulas), written
    into the given arrays; ``column_joint`` ``(C,)`` is the joint of each column, ``R`` ``(J + 2, 3, 3)``
    and ``t`` ``(J, 3)`` are work space (each joint's world rotation and origin on return)."""
    parent = _int_field(tree_ints, TREE_PARENT)
    J = parent.shape[0]
    revolute = _int_field(tree_ints, TREE_REVOLUTE)
    r0_identity = _int_field(tree_ints, TREE_R0_IDENTITY)
    t0_nonzero = _int_field(tree_ints, TREE_T0_NONZERO)
    r_identity = _int_field(tree_ints, TREE_R_IDENTITY)
    v_index = _int_field(tree_ints, TREE_V_INDEX)
    owner = _int_field(tree_ints, TREE_OWNER)
    P = owner.shape[0]
    support = _int_field(tree_ints, TREE_SUPPORT).reshape(P, J)
    R0 = _float_field(tree_floats, tree_ints, TREE_R0).reshape(J, 3, 3)
    t0 = _float_field(tree_floats, tree_ints, TREE_T0).reshape(J, 3)
    axis = _float_field(tree_floats, tree_ints, TREE_AXIS).reshape(J, 3)
    offset = _float_field(tree_floats, tree_ints, TREE_OFFSET).reshape(P, 3)
    R_pre, turn = R[J], R[J + 1]
    for j in range(J):
        p = parent[j]
        # R_p is the identity (a chain of prismatic joints from the root): its products are skipped.
        par_identity = p < 0 or r_identity[p] != 0
        # Placement in the parent: R_pre = R_p R0_j, t_pre = t_p + R_p t0_j.
        for a in range(3):
            t[j, a] = 0.0 if p < 0 else t[p, a]
        if par_identity:
            pre_identity = r0_identity[j] != 0
            for a in range(3):
                for b in range(3):
                    R_pre[a, b] = R0[j, a, b]
            if t0_nonzero[j]:
                for a in range(3):
                    t[j, a] += t0[j, a]
        else:
            pre_identity = False
            for a in range(3):
                for b in range(3):
                    if r0_identity[j]:
                        R_pre[a, b] = R[p, a, b]
                    else:
                        R_pre[a, b] = R[p, a, 0] * R0[j, 0, b] + R[p, a, 1] * R0[j, 1, b] + R[p, a, 2] * R0[j, 2, b]
            if t0_nonzero[j]:
                for a in range(3):
                    t[j, a] += R[p, a, 0] * t0[j, 0] + R[p, a, 1] * t0[j, 1] + R[p, a, 2] * t0[j, 2]
        x, y, z = axis[j, 0], axis[j, 1], axis[j, 2]
        if revolute[j]:
            # Rot(a, q) = I + sin q [a]x + (1 - cos q) [a]x^2.
            s, c1 = math.sin(q[v_index[j]]), 1.0 - math.cos(q[v_index[j]])
            K = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
            for a in range(3):
                for b in range(3):
                    k2 = K[a][0] * K[0][b] + K[a][1] * K[1][b] + K[a][2] * K[2][b]
                    turn[a, b] = (1.0 if a == b else 0.0) + s * K[a][b] + c1 * k2
            for a in range(3):
                for b in range(3):
                    if pre_identity:
                        R[j, a, b] = turn[a, b]
                    else:
                        R[j, a, b] = R_pre[a, 0] * turn[0, b] + R_pre[a, 1] * turn[1, b] + R_pre[a, 2] * turn[2, b]
        else:
            for a in range(3):
                for b in range(3):
                    R[j, a, b] = R_pre[a, b] if not pre_identity else (1.0 if a == b else 0.0)
            for a in range(3):
                w = R[j, a, 0] * x + R[j, a, 1] * y + R[j, a, 2] * z
                t[j, a] += w * q[v_index[j]]
    for i in range(P):
        j = owner[i]
        for a in range(3):
            positions[i, a] = t[j, a] + (R[j, a, 0] * offset[i, 0] + R[j, a, 1] * offset[i, 1]
                                         + R[j, a, 2] * offset[i, 2])
    C = column_joint.shape[0]
    for c in range(C):
        j = column_joint[c]
        w0 = R[j, 0, 0] * axis[j, 0] + R[j, 0, 1] * axis[j, 1] + R[j, 0, 2] * axis[j, 2]
        w1 = R[j, 1, 0] * axis[j, 0] + R[j, 1, 1] * axis[j, 1] + R[j, 1, 2] * axis[j, 2]
        w2 = R[j, 2, 0] * axis[j, 0] + R[j, 2, 1] * axis[j, 1] + R[j, 2, 2] * axis[j, 2]
        for i in range(P):
            if not support[i, j]:
                linear[i, 0, c] = linear[i, 1, c] = linear[i, 2, c] = 0.0
            elif revolute[j]:
                d0, d1, d2 = positions[i, 0] - t[j, 0], positions[i, 1] - t[j, 1], positions[i, 2] - t[j, 2]
                linear[i, 0, c] = w1 * d2 - w2 * d1
                linear[i, 1, c] = w2 * d0 - w0 * d2
                linear[i, 2, c] = w0 * d1 - w1 * d0
            else:
                linear[i, 0, c], linear[i, 1, c], linear[i, 2, c] = w0, w1, w2
        for k in range(angular_of.shape[0]):
            on = revolute[j] != 0 and support[angular_of[k], j] != 0
            angular[k, 0, c] = w0 if on else 0.0
            angular[k, 1, c] = w1 if on else 0.0
            angular[k, 2, c] = w2 if on else 0.0


@njit(cache=True)
def batch_point_kinematics(q, tree_floats, tree_ints, column_joint, angular_of):
    """:func:`point_kinematics` of every configuration of ``q`` ``(M, nq)``: positions ``(M, P, 3)``,
    linear ``(M, P, 3, C)`` and angular ``(M, A, 3, C)`` Jacobian columns."""
    M = q.shape[0]
    J = _int_field(tree_ints, TREE_PARENT).shape[0]
    P = _int_field(tree_ints, TREE_OWNER).shape[0]
    C, A = column_joint.shape[0], angular_of.shape[0]
    positions = np.empty((M, P, 3))
    linear = np.empty((M, P, 3, C))
    angular = np.empty((M, A, 3, C))
    R, t = np.empty((J + 2, 3, 3)), np.empty((J, 3))
    for m in range(M):
        point_kinematics(q[m], tree_floats, tree_ints, column_joint, angular_of, positions[m], linear[m], angular[m],
                         R, t)
    return positions, linear, angular


# ------------------------------------------------------------------------------ box QP
@njit(cache=True, inline="always")
def _lu_solve(K, b, x):
    """``x = K^{-1} b`` by LU with partial pivoting (``K`` and ``b`` are overwritten)."""
    n = b.shape[0]
    for k in range(n):
        p, big = k, abs(K[k, k])
        for i in range(k + 1, n):
            if abs(K[i, k]) > big:
                p, big = i, abs(K[i, k])
        if p != k:
            for j in range(n):
                K[k, j], K[p, j] = K[p, j], K[k, j]
            b[k], b[p] = b[p], b[k]
        pivot = K[k, k]
        for i in range(k + 1, n):
            f = K[i, k] / pivot
            for j in range(k + 1, n):
                K[i, j] -= f * K[k, j]
            b[i] -= f * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= K[i, j] * x[j]
        x[i] = s / K[i, i]


def box_qp_work(n: int) -> np.ndarray:
    """Work space of :func:`box_qp_row` for ``n`` variables."""
    return np.empty((n + 6, n))


@njit(cache=True)
def box_qp_row(H, r, lower, upper, max_iterations, u, work):
    r"""One row of :func:`.safety_filter.solve_box_qp`: :math:`\min_u \tfrac12 (u - r)^T H (u - r)` s.t.
    ``lower <= u <= upper`` by block principal pivoting, the minimiser written into ``u``; returns whether
    the pivoting settled (else ``u`` is ``r`` clipped into the box). ``work``: :func:`box_qp_work`."""
    n = r.shape[0]
    K = work[:n]
    Hr, b, x, grad, at_lower, at_upper = work[n], work[n + 1], work[n + 2], work[n + 3], work[n + 4], work[n + 5]
    for i in range(n):
        u[i] = min(max(r[i], lower[i]), upper[i])
        at_lower[i], at_upper[i] = 1.0 if r[i] < lower[i] else 0.0, 1.0 if r[i] > upper[i] else 0.0
        s = 0.0
        for j in range(n):
            s += H[i, j] * r[j]
        Hr[i] = s
    settled = False
    for _ in range(max_iterations):
        for i in range(n):
            fixed = at_lower[i] != 0.0 or at_upper[i] != 0.0
            for j in range(n):
                K[i, j] = (1.0 if i == j else 0.0) if fixed else H[i, j]
            b[i] = lower[i] if at_lower[i] != 0.0 else (upper[i] if at_upper[i] != 0.0 else Hr[i])
        _lu_solve(K, b, x)
        done = True
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += H[i, j] * (x[j] - r[j])
            grad[i] = s
        for i in range(n):  # the bound flags are 0.0 / 1.0
            was_low, was_high = at_lower[i] != 0.0, at_upper[i] != 0.0
            fixed = was_low or was_high
            low, high = not fixed and x[i] < lower[i], not fixed and x[i] > upper[i]
            wrong_low, wrong_high = was_low and grad[i] < 0.0, was_high and grad[i] > 0.0
            if low or high or wrong_low or wrong_high:
                done = False
            at_lower[i] = 1.0 if (was_low and not wrong_low) or low else 0.0
            at_upper[i] = 1.0 if (was_high and not wrong_high) or high else 0.0
        if done:
            for i in range(n):
                u[i] = min(max(x[i], lower[i]), upper[i])
            settled = True
            break
    return settled


@njit(cache=True)
def solve_box_qp(H, r, lower, upper, max_iterations=12):
    """:func:`box_qp_row` for every row: ``(u (M, n), settled (M,))`` (the batched signature of
    :func:`.safety_filter.solve_box_qp`)."""
    M, n = r.shape
    u = np.empty((M, n))
    settled = np.empty(M, dtype=np.bool_)
    work = np.empty((n + 6, n))
    for m in range(M):
        settled[m] = box_qp_row(H[m], r[m], lower[m], upper[m], max_iterations, u[m], work)
    return u, settled


# ------------------------------------------------------------------------------ the filter
@njit(cache=True)
def filter_rows(q, ref, prev, offsets, points, targets, floats, ints, strict, u, status, intervened, scratch):
    r"""The safety filter on a batch (``SafetyFilter.filter_batch``'s steps for every row).

    Args:
        q: ``(M, nq)``; ref: ``(M, 5)``; prev: ``(M, 5)`` or ``(0, 5)`` (no acceleration limit);
            offsets: ``(M,)`` or ``(0,)`` (the default offset; NaN rows too); points: ``(M, 3)`` or
            ``(0, 3)`` (no keep-out; non-finite rows too); targets: ``(M, 3)`` or ``(0, 3)`` (the
            measured arm joints; non-finite rows too).
        floats, ints: the packed kinematic tree of the filter's points (``TREE_*`` fields: the cost
            frame first, the guard points, the keep-out frame last), then its limits and weights
            (``F_*`` / ``I_*`` fields).
        strict: a row whose given keep-out point or position targets are not finite gets
            :data:`REJECTED_INPUT` and nothing else (``False``: they count as not given).

        u, status, intervened, scratch: the outputs, ``(M, 5)``, ``(M,)`` int8, ``(M,)`` bool and
            ``(M, scratch_width(R))`` (a numba call pays more for arrays it returns than for those it is given).

    Returns:
        The number of rows with status :data:`PENDING_BOX` / :data:`PENDING_LADDER`, which are for the
        caller, their QP data in ``scratch``.
    """
    M = q.shape[0]
    has_prev, has_offsets = prev.shape[0] > 0, offsets.shape[0] > 0
    has_points, has_targets = points.shape[0] > 0, targets.shape[0] > 0
    v_lower, v_upper = _float_field(floats, ints, F_V_LOWER), _float_field(floats, ints, F_V_UPPER)
    a_dt = _float_field(floats, ints, F_A_DT)
    q_lower, q_upper = _float_field(floats, ints, F_Q_LOWER), _float_field(floats, ints, F_Q_UPPER)
    brake_a_dt, brake_scale = _float_field(floats, ints, F_BRAKE_A_DT), _float_field(floats, ints, F_BRAKE_SCALE)
    brake_return = _float_field(floats, ints, F_BRAKE_RETURN)
    sqrt_twist = _float_field(floats, ints, F_SQRT_TWIST)
    joint_weight = _float_field(floats, ints, F_JOINT_WEIGHT).reshape(5, 5)
    phases = _float_field(floats, ints, F_PHASES)
    normal = _float_field(floats, ints, F_NORMAL)
    hs_max_acceleration = _float_field(floats, ints, F_HS_MAX_ACCELERATION)
    hs_q_lower, hs_q_upper = _float_field(floats, ints, F_HS_Q_LOWER), _float_field(floats, ints, F_HS_Q_UPPER)
    hs_stopping = _float_field(floats, ints, F_HS_STOPPING)
    ko_axes = _float_field(floats, ints, F_KO_AXES)
    sc = _float_field(floats, ints, F_SCALARS)
    arm = _int_field(ints, I_ARM)
    column_joint = _int_field(ints, I_COLUMN_JOINT)
    hs_limited_command, hs_limited_joint = _int_field(ints, I_HS_LIMITED_COMMAND), _int_field(ints, I_HS_LIMITED_JOINT)
    flags = _int_field(ints, I_FLAGS)
    i_yaw, enabled, half_space = flags[G_YAW], flags[G_ENABLED] != 0, flags[G_HALF_SPACE] != 0
    num_guard, keep_out, max_iterations = flags[G_NUM_GUARD], flags[G_KEEP_OUT] != 0, flags[G_MAX_ITERATIONS]
    base_speed, tol, unbounded, dt = sc[S_BASE_SPEED], sc[S_TOLERANCE], sc[S_UNBOUNDED], sc[S_DT]
    K = phases.shape[0]
    S = num_guard + (1 if keep_out else 0)
    n_rows = K + S
    h_col = scratch_h(n_rows)

    J = _int_field(ints, TREE_PARENT).shape[0]
    P = _int_field(ints, TREE_OWNER).shape[0]
    C = column_joint.shape[0]
    angular_of = np.zeros(1, dtype=np.int64)  # the cost frame (point 0)
    # Work space, carved from one allocation.
    work = np.empty(3 * P + 3 * P * C + 3 * C + 9 * (J + 2) + 3 * J + 6 * 5 + 25 + 30 + 6 * n_rows + 55)
    o = 0
    positions = work[o : o + 3 * P].reshape(P, 3)
    o += 3 * P
    linear = work[o : o + 3 * P * C].reshape(P, 3, C)
    o += 3 * P * C
    angular = work[o : o + 3 * C].reshape(1, 3, C)
    o += 3 * C
    R = work[o : o + 9 * (J + 2)].reshape(J + 2, 3, 3)
    o += 9 * (J + 2)
    t = work[o : o + 3 * J].reshape(J, 3)
    o += 3 * J
    r, lower, upper = work[o : o + 5], work[o + 5 : o + 10], work[o + 10 : o + 15]
    lower0, upper0, x = work[o + 15 : o + 20], work[o + 20 : o + 25], work[o + 25 : o + 30]
    o += 30
    H = work[o : o + 25].reshape(5, 5)
    o += 25
    B = work[o : o + 30].reshape(6, 5)
    o += 30
    G = work[o : o + 5 * n_rows].reshape(n_rows, 5)
    G[:] = 0.0
    o += 5 * n_rows
    h = work[o : o + n_rows]
    o += n_rows
    box_work = work[o : o + 55].reshape(11, 5)
    pending = 0
    a_b = min(a_dt[0], a_dt[1])
    for m in range(M):
        for k in range(5):
            u[m, k] = 0.0
        status[m], intervened[m] = STATUS_OK, False
        # Validation: a non-finite row gets its status and the braking command.
        valid_state = True
        for j in range(q.shape[1]):
            valid_state &= math.isfinite(q[m, j])
        valid_ref, valid_prev = True, True
        for k in range(5):
            valid_ref &= math.isfinite(ref[m, k])
            if has_prev:
                valid_prev &= math.isfinite(prev[m, k])
        if not (valid_state and valid_ref and valid_prev):
            status[m] = STATUS_INVALID_STATE if not valid_state else STATUS_INVALID_REFERENCE
            intervened[m] = True
            if has_prev and valid_prev:
                speed = math.hypot(prev[m, 0], prev[m, 1])
                factor = 1.0 - a_b / speed if speed > a_b else 0.0
                for k in range(5):
                    u[m, k] = prev[m, k] - min(max(prev[m, k], -a_dt[k]), a_dt[k])
                u[m, 0], u[m, 1] = prev[m, 0] * factor, prev[m, 1] * factor
            continue
        if strict:
            finite = True
            for a in range(3):
                if has_targets:
                    finite &= math.isfinite(targets[m, a])
                if has_points:
                    finite &= math.isfinite(points[m, a])
            if not finite:
                status[m] = REJECTED_INPUT
                continue
        # The reference's base part scaled into the speed circle (direction kept).
        for k in range(5):
            r[k] = ref[m, k]
        speed = math.hypot(r[0], r[1])
        if speed > base_speed:
            f = base_speed / speed
            r[0], r[1] = r[0] * f, r[1] * f
        if not enabled:
            for k in range(5):
                u[m, k] = min(max(r[k], v_lower[k]), v_upper[k])
                intervened[m] |= not abs(u[m, k] - ref[m, k]) <= tol
            continue

        # Box: velocity ranges, braking-aware position bounds (arm), acceleration window.
        use_targets = has_targets
        if has_targets:
            for a in range(3):
                use_targets &= math.isfinite(targets[m, a])
        for k in range(5):
            lower0[k], upper0[k] = v_lower[k], v_upper[k]
        for a in range(3):
            arm_q = targets[m, a] if use_targets else q[m, arm[a]]
            up = _braking_speed(q_upper[a] - arm_q, sc[S_GAIN_DT], brake_a_dt[a], brake_scale[a], brake_return[a])
            down = _braking_speed(arm_q - q_lower[a], sc[S_GAIN_DT], brake_a_dt[3 + a], brake_scale[3 + a],
                                  brake_return[3 + a])
            upper0[2 + a] = min(upper0[2 + a], up)
            lower0[2 + a] = max(lower0[2 + a], -down)
        crossed = False
        for k in range(5):
            if has_prev:
                lower[k] = max(lower0[k], prev[m, k] - a_dt[k])
                upper[k] = min(upper0[k], prev[m, k] + a_dt[k])
            else:
                lower[k], upper[k] = lower0[k], upper0[k]
            crossed |= lower[k] > upper[k] + tol
            upper[k] = max(upper[k], lower[k])

        # Kinematics, columns turned from the world slides to the base frame through the yaw.
        point_kinematics(q[m], floats, ints, column_joint, angular_of, positions, linear, angular, R, t)
        c, s = math.cos(q[m, i_yaw]), math.sin(q[m, i_yaw])
        for a in range(3):
            for i in range(P):
                jx, jy = linear[i, a, 0], linear[i, a, 1]
                linear[i, a, 0] = c * jx + s * jy
                linear[i, a, 1] = c * jy - s * jx
            ax, ay = angular[0, a, 0], angular[0, a, 1]
            angular[0, a, 0] = c * ax + s * ay
            angular[0, a, 1] = c * ay - s * ax
        # H = B^T B + W_u, B = W_nu^{1/2} [J_v; J_w] of the cost frame.
        for k in range(C):
            for a in range(3):
                B[a, k] = linear[0, a, k] * sqrt_twist[a]
                B[3 + a, k] = angular[0, a, k] * sqrt_twist[3 + a]
        for a in range(5):
            for b in range(5):
                acc = 0.0
                for k in range(6):
                    acc += B[k, a] * B[k, b]
                H[a, b] = acc + joint_weight[a, b]
        # Table rows (guard points 1..num_guard) and the keep-out row (the last point).
        for i in range(K, n_rows):
            for k in range(5):
                G[i, k] = 0.0
            h[i] = unbounded
        if half_space:
            offset = sc[S_DEFAULT_OFFSET]
            if has_offsets:
                o = offsets[m]
                offset = o if o == o else offset
                offset = _FLOAT_MAX if o == math.inf else (-_FLOAT_MAX if o == -math.inf else offset)
            share_dt = sc[S_HS_SHARE] * dt
            gain_dt = sc[S_HS_GAIN] / dt
            for g in range(num_guard):
                row, point = K + g, 1 + g
                capacity = 0.0
                for k in range(5):
                    rate = normal[0] * linear[point, 0, k] + normal[1] * linear[point, 1, k] \
                        + normal[2] * linear[point, 2, k]
                    G[row, k] = -rate
                    cap = abs(rate) * hs_max_acceleration[k]
                    for ll in range(hs_limited_command.shape[0]):
                        if hs_limited_command[ll] == k:
                            q_cmd = q[m, hs_limited_joint[ll]]
                            room = hs_q_upper[k] - q_cmd if rate > 0.0 else q_cmd - hs_q_lower[k]
                            cap *= min(max(room / hs_stopping[k], 0.0), 1.0)
                    capacity = cap if k == 0 else capacity + cap
                clearance = positions[point, 0] * normal[0] + positions[point, 1] * normal[1] \
                    + positions[point, 2] * normal[2] - offset
                a_n = max(share_dt * capacity, 1e-12)
                h[row] = _braking_speed(clearance, gain_dt, a_n, 2.0 * sc[S_HS_GAIN] / (a_n * dt), math.inf)
        if keep_out and has_points:
            last = P - 1
            d0 = ko_axes[0] * (positions[last, 0] - points[m, 0])
            d1 = ko_axes[1] * (positions[last, 1] - points[m, 1])
            d2 = ko_axes[2] * (positions[last, 2] - points[m, 2])
            d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if math.isfinite(d) and d > 0.0:
                n0, n1, n2 = d0 / d, d1 / d, d2 / d
                for k in range(5):
                    G[n_rows - 1, k] = -(n0 * linear[last, 0, k] + n1 * linear[last, 1, k] + n2 * linear[last, 2, k])
                h[n_rows - 1] = _braking_speed(sc[S_KO_SHARE] * (d - sc[S_KO_DISTANCE]), sc[S_KO_GAIN_DT],
                                               sc[S_KO_A_DT], sc[S_KO_SCALE], math.inf)

        # 1. pass-through: the reference in the box and on the right side of every soft row.
        inside = True
        for k in range(5):
            inside &= r[k] >= lower[k] - tol and r[k] <= upper[k] + tol
            u[m, k] = min(max(r[k], lower[k]), upper[k])
        for i in range(K, n_rows):
            g_r = G[i, 0] * r[0] + G[i, 1] * r[1] + G[i, 2] * r[2] + G[i, 3] * r[3] + G[i, 4] * r[4]
            inside &= g_r <= h[i] + tol
        if inside:
            for k in range(5):
                intervened[m] |= not abs(u[m, k] - ref[m, k]) <= tol
            continue
        # 2. the box-constrained QP (rows whose box is empty go to the ladder as they are).
        code = STATUS_OK
        if crossed:
            code = PENDING_LADDER
        elif box_qp_row(H, r, lower, upper, max_iterations, x, box_work):
            for k in range(5):
                u[m, k] = x[k]
        else:
            code = PENDING_BOX
        # The speed polygon with a vertex on the solution's direction, then every row checked.
        if code != PENDING_BOX:
            theta = math.atan2(u[m, 1], u[m, 0])
            for i in range(K):
                G[i, 0], G[i, 1] = math.cos(theta + phases[i]), math.sin(theta + phases[i])
                h[i] = sc[S_INRADIUS]
            for i in range(n_rows):
                g_u = G[i, 0] * u[m, 0] + G[i, 1] * u[m, 1] + G[i, 2] * u[m, 2] + G[i, 3] * u[m, 3] \
                    + G[i, 4] * u[m, 4]
                if not g_u <= h[i] + tol:
                    code = PENDING_LADDER
        status[m] = code
        if code == STATUS_OK:
            for k in range(5):
                intervened[m] |= not abs(u[m, k] - ref[m, k]) <= tol
            continue
        # 3. for the caller: the general QP and the fallback ladder (or the box QP's general solver).
        pending += 1
        for k in range(5):
            scratch[m, SCRATCH_R + k], scratch[m, SCRATCH_LOWER + k] = r[k], lower[k]
            scratch[m, SCRATCH_UPPER + k], scratch[m, SCRATCH_LOWER0 + k] = upper[k], lower0[k]
            scratch[m, SCRATCH_UPPER0 + k] = upper0[k]
            for b in range(5):
                scratch[m, SCRATCH_H + 5 * k + b] = H[k, b]
        scratch[m, SCRATCH_CROSSED] = 1.0 if crossed else 0.0
        for i in range(n_rows):
            for k in range(5):
                scratch[m, SCRATCH_G + 5 * i + k] = G[i, k]
            scratch[m, h_col + i] = h[i]
    return pending


@njit(cache=True)
def filter_one(q, ref, prev, offset, point, targets, floats, ints, u):
    """:func:`filter_rows` (``strict``) on one robot: ``q`` ``(nq,)``, ``ref`` ``(5,)``, ``prev`` ``(5,)`` or
    ``(0,)``, ``offset`` (NaN: the default), ``point`` and ``targets`` ``(3,)`` or ``(0,)``; writes ``u``
    ``(5,)`` and returns ``(status, intervened)``. A pending status is for the caller to redo through
    :func:`filter_rows` (whose scratch it needs)."""
    status = np.empty(1, dtype=np.int8)
    intervened = np.empty(1, dtype=np.bool_)
    offsets = np.full(1, offset) if offset == offset else np.empty(0)
    K = _float_field(floats, ints, F_PHASES).shape[0]
    flags = _int_field(ints, I_FLAGS)
    scratch = np.empty((1, scratch_width(K + flags[G_NUM_GUARD] + (1 if flags[G_KEEP_OUT] else 0))))
    strict = np.bool_(True)  # a typed bool, not a literal: the batch call's compiled filter_rows serves
    filter_rows(q.reshape(1, -1), ref.reshape(1, 5), prev.reshape(-1, 5), offsets, point.reshape(-1, 3),
                targets.reshape(-1, 3), floats, ints, strict, u.reshape(1, 5), status, intervened, scratch)
    return status[0], intervened[0]
