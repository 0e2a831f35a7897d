"""A persistent, warm-started OSQP workspace for a QP whose sizes never change.

``qpsolvers``' OSQP interface builds a new ``osqp.OSQP`` (factorisation included) on every
call. Here the workspace is set up once, with a fixed sparsity pattern that covers every
entry that can ever be non-zero (dense ``H`` upper triangle; ``A = [I; G]`` with ``G``
dense), and each later call only ``update()``\\ s the values (``Px``, ``Ax``, ``q``, ``l``,
``u``) and solves, starting from the previous solution (OSQP's ``warm_starting``).

OSQP's form is ``min 1/2 x^T P x + q^T x  s.t.  l <= A x <= u``; the QP's bounds are the
identity rows of ``A``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import osqp
import scipy.sparse as sp


class StackedQP(Protocol):
    """The data of ``min 1/2 x^T H x + g^T x  s.t.  lower_all <= [I; G] x <= upper_all`` that the workspace reads
    (:class:`~hybrid_transport.kinematics.qp.QuadraticProgram` is one): ``A = [I; G]`` dense, ``lower`` and
    ``upper`` the box part of the bounds."""

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lower_all: np.ndarray
    upper_all: np.ndarray

#: Settings that make OSQP agree with the active-set solvers to about 1e-7 on these QPs.
DEFAULT_SETTINGS: dict[str, float | int | bool] = {
    "eps_abs": 1e-8,
    "eps_rel": 1e-8,
    "polishing": True,
    "max_iter": 10000,
    "verbose": False,
    "warm_starting": True,
}


class OSQPWorkspace:
    """Solve a sequence of same-shaped QPs with one OSQP workspace.

    Args:
        n: number of variables.
        m: number of general inequality rows (``G`` is ``(m, n)``).
        settings: OSQP settings overriding :data:`DEFAULT_SETTINGS`.
    """

    def __init__(self, n: int, m: int, **settings: float | int | bool) -> None:
        self.n = n
        self.m = m
        self.settings = {**DEFAULT_SETTINGS, **settings}
        # Upper triangle of H, column by column (CSC order).
        cols, rows = zip(*[(j, i) for j in range(n) for i in range(j + 1)])
        self._p_rows = np.array(rows, dtype=np.intp)
        self._p_cols = np.array(cols, dtype=np.intp)
        p_indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        self._P = sp.csc_matrix(
            (np.zeros(len(rows)), self._p_rows.astype(np.int64), p_indptr.astype(np.int64)), shape=(n, n)
        )
        # A = [I; G] dense: every column holds all n + m rows.
        a_rows = np.tile(np.arange(n + m), n)
        a_indptr = np.arange(0, (n + m) * n + 1, n + m)
        self._A = sp.csc_matrix((np.zeros((n + m) * n), a_rows, a_indptr), shape=(n + m, n))
        self._solver: osqp.OSQP | None = None
        #: How many times the workspace was set up (1 after the first solve, and it stays 1).
        self.setup_count = 0

    def solve(self, qp: StackedQP) -> np.ndarray | None:
        """Solve ``qp`` (its ``H, g, A, lower_all, upper_all``); ``None`` if OSQP did not solve it.

        Crossed bounds (``l > u``, which OSQP refuses as invalid data) are reported as a
        failure without touching the workspace.
        """
        if float(np.maximum.reduce(qp.lower_all - qp.upper_all)) > 0.0:
            return None
        Px = qp.H[self._p_rows, self._p_cols]
        Ax = qp.A.ravel(order="F")  # G_changed is not trusted here: OSQP's update is cheap next to its solve
        if self._solver is None:
            self._P.data[:] = Px
            self._A.data[:] = Ax
            solver = osqp.OSQP()
            solver.setup(self._P, qp.g, self._A, qp.lower_all, qp.upper_all, **self.settings)
            self._solver = solver
            self.setup_count += 1
        else:
            self._solver.update(q=qp.g, l=qp.lower_all, u=qp.upper_all, Px=Px, Ax=Ax)
        result = self._solver.solve(raise_error=False)
        if result.info.status_val != osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(result.x)):
            return None
        return np.clip(result.x, qp.lower, qp.upper)  # OSQP meets the bounds only to its tolerance
