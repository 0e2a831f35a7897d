"""The persistent OSQP workspace: set up once, updated in place, same answers as DAQP."""

from __future__ import annotations

import numpy as np

from hybrid_transport.kinematics.osqp_workspace import OSQPWorkspace
from hybrid_transport.kinematics.qp import DaqpDirect, QuadraticProgram


def _random_qp(rng: np.random.Generator, qp: QuadraticProgram) -> None:
    n, m = qp.n, qp.m
    A = rng.normal(size=(n + 3, n))
    qp.H[:] = A.T @ A + 0.01 * np.eye(n)
    qp.g[:] = rng.normal(size=n)
    qp.G[:] = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.7)  # zeros come and go
    qp.G_changed = True
    qp.h[:] = rng.uniform(0.0, 1.0, size=m)
    qp.lower[:] = -rng.uniform(0.05, 1.0, size=n)
    qp.upper[:] = rng.uniform(0.05, 1.0, size=n)


def test_sequence_of_problems_matches_daqp_with_one_setup() -> None:
    rng = np.random.default_rng(0)
    qp = QuadraticProgram(5, 4)
    workspace, daqp_solver = OSQPWorkspace(5, 4), DaqpDirect(5, 4)
    for _ in range(100):
        _random_qp(rng, qp)
        x_osqp = workspace.solve(qp)
        x_daqp = daqp_solver.solve(qp)
        assert x_osqp is not None and x_daqp is not None
        np.testing.assert_allclose(x_osqp, x_daqp, atol=1e-6)
    assert workspace.setup_count == 1  # updated, never rebuilt


def test_infeasible_and_crossed_problems_return_none_and_keep_the_workspace() -> None:
    rng = np.random.default_rng(1)
    qp = QuadraticProgram(3, 2)
    workspace = OSQPWorkspace(3, 2)
    _random_qp(rng, qp)
    assert workspace.solve(qp) is not None
    # Rows that contradict each other: x0 + x1 <= -1 and -(x0 + x1) <= -1.
    qp.G[:] = [[1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]
    qp.G_changed = True
    qp.h[:] = [-1.0, -1.0]
    assert workspace.solve(qp) is None
    # Crossed bounds are invalid data for OSQP: refused before it sees them.
    _random_qp(rng, qp)
    qp.lower[0], qp.upper[0] = 0.5, 0.4
    assert workspace.solve(qp) is None
    _random_qp(rng, qp)
    assert workspace.solve(qp) is not None
