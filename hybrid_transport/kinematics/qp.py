r"""Assemble tasks and limits into one QP and solve it by solver name.

The differential-IK QP over the command ``u`` (``dim`` entries) is

.. math::

    \min_u\ \tfrac12 u^T H u + g^T u \quad \text{s.t.} \quad
    \text{lower} \le u \le \text{upper}, \quad G u \le h,

with :math:`H = \lambda I + \sum_t H_t`, :math:`g = \sum_t g_t` from the tasks
(:mod:`.tasks`; :math:`\lambda` a small Levenberg-Marquardt damping) and the bounds and rows
from the limits (:mod:`.limits`). The buffers are allocated once (:class:`QuadraticProgram`)
with a fixed number of rows, and rebuilt in place each call.

Solvers (:data:`SOLVERS`):

* ``"daqp"``, ``"quadprog"``, ``"proxqp"``, ``"osqp"``: through ``qpsolvers.solve_problem``;
* ``"daqp_direct"``: a persistent, warm-started ``daqp.Model`` on the stacked buffers,
  skipping ``qpsolvers``' per-call repacking (same solver, same answer, less overhead);
* ``"osqp_persistent"``: one warm-started OSQP workspace (:mod:`.osqp_workspace`).

:data:`DEFAULT_SOLVER` is ``"daqp_direct"``, the fastest in ``hybrid-transport bench ik``
(median safety-filter call on the 2-vCPU machine: daqp_direct ~17 us, daqp via qpsolvers
~38, quadprog ~50, osqp_persistent ~68, proxqp ~110, osqp via qpsolvers ~720; all agree
to 1e-7).

Crossed bounds (``lower > upper``) are reported as infeasible before any solver sees them:
DAQP may return a "solution" for them and ProxQP iterates to its limit.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import daqp
import numpy as np
import qpsolvers

from hybrid_transport.kinematics.command_space import CommandSpace
from hybrid_transport.kinematics.limits import UNBOUNDED, Limit
from hybrid_transport.kinematics.osqp_workspace import OSQPWorkspace
from hybrid_transport.kinematics.robot_model import RobotModel
from hybrid_transport.kinematics.state import KinematicState
from hybrid_transport.kinematics.tasks import Task

DAQP_INFEASIBLE = -1  # daqp exitflag for a primal-infeasible problem

SOLVERS = ("daqp_direct", "daqp", "quadprog", "proxqp", "osqp", "osqp_persistent")
DEFAULT_SOLVER = "daqp_direct"

#: Per-solver settings for ``qpsolvers`` (tight tolerances, so that every solver gives the same answer).
QPSOLVERS_SETTINGS: dict[str, dict[str, float | int | bool]] = {
    "daqp": {},
    "quadprog": {},
    # ProxQP needs the duality-gap test to reach active-set accuracy (else ~1e-5 off at active bounds).
    "proxqp": {
        "backend": "dense",
        "eps_abs": 1e-10,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-10,
        "eps_duality_gap_rel": 0.0,
        "max_iter": 2000,
    },
    "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": True, "max_iter": 10000},
}


class QPStatus(enum.IntEnum):
    """Outcome of one QP solve."""

    SOLVED = 0
    INFEASIBLE = 1  # some lower bound exceeds its upper bound, or the solver reports infeasibility
    FAILED = 2  # the solver did not return a finite solution


class QuadraticProgram:
    r"""Preallocated QP data for ``n`` variables and ``m`` general rows.

    The stacked arrays are what DAQP and OSQP take as is:
    ``A = [I; G]`` ``(n + m, n)``, ``lower_all = [lower; -UNBOUNDED]``, ``upper_all = [upper; h]``;
    ``G``, ``h``, ``lower`` and ``upper`` are views into them. ``G_changed`` tells persistent
    solvers whether ``G`` must be reloaded (writers set it, the solver clears it).
    """

    def __init__(self, n: int, m: int) -> None:
        self.n = n
        self.m = m
        self.H = np.zeros((n, n))
        self.g = np.zeros(n)
        self.A = np.zeros((n + m, n))
        self.A[:n] = np.eye(n)
        self.G = self.A[n:]
        self.lower_all = np.full(n + m, -UNBOUNDED)
        self.upper_all = np.full(n + m, UNBOUNDED)
        self.lower = self.lower_all[:n]
        self.upper = self.upper_all[:n]
        self.h = self.upper_all[n:]
        self.H_diagonal = self.H.reshape(-1)[:: n + 1]
        #: Set by whoever writes ``G``; a persistent solver then reloads it (and clears the flag).
        self.G_changed = True

    def reset_objective(self, damping: float) -> None:
        """``H = damping * I``, ``g = 0``."""
        self.H.fill(0.0)
        self.H_diagonal[:] = damping
        self.g.fill(0.0)

    def reset_bounds(self) -> None:
        """``lower = -UNBOUNDED``, ``upper = +UNBOUNDED`` (limits then tighten them)."""
        self.lower.fill(-UNBOUNDED)
        self.upper.fill(UNBOUNDED)

    def violation(self, u: np.ndarray) -> float:
        """Largest constraint violation of ``u`` (``<= 0`` when ``u`` is feasible)."""
        r = self.A @ u
        above = r - self.upper_all
        np.subtract(self.lower_all, r, out=r)
        np.maximum(above, r, out=above)
        return float(np.maximum.reduce(above))

    def bounds_crossed(self) -> bool:
        """True when some ``lower > upper``: the bounds alone are infeasible."""
        return float(np.maximum.reduce(self.lower - self.upper)) > 0.0


class QPSolver(Protocol):
    """Solves a :class:`QuadraticProgram`; returns a finite solution within the bounds
    ``lower <= u <= upper`` (exactly: approximate solvers clip their tolerance excess), or
    ``None`` on failure."""

    def solve(self, qp: QuadraticProgram) -> np.ndarray | None: ...


class DaqpDirect:
    r"""DAQP without ``qpsolvers``: one persistent ``daqp.Model`` on the stacked buffers.

    The bounds are DAQP's simple bounds, then ``G``'s rows; each call ``update()``\ s the data
    and solves warm-started from the previous active set. A failure other than infeasibility
    is retried once cold (``daqp.solve``), so a stale warm start can never cost a solution.
    """

    #: DAQP's feasibility tolerance (its default, 1e-6, would let inactive bounds be exceeded by that much).
    PRIMAL_TOL = 1e-10

    def __init__(self, n: int, m: int) -> None:
        self._sense = np.zeros(n + m, dtype=np.int32)
        self._model: daqp.Model | None = None
        self.last_exitflag = 0

    def solve(self, qp: QuadraticProgram) -> np.ndarray | None:
        exitflag = 0
        if self._model is None:
            model = daqp.Model()
            # setup() fails (and leaves no workspace) on data it cannot start from, e.g. crossed bounds.
            if model.setup(qp.H, qp.g, qp.G, qp.upper_all, qp.lower_all, self._sense)[0] >= 0:
                model.settings = {"primal_tol": self.PRIMAL_TOL}
                self._model = model
        elif qp.m and qp.G_changed:
            self._model.update(H=qp.H, f=qp.g, A=qp.G, bupper=qp.upper_all, blower=qp.lower_all)
        else:
            self._model.update(H=qp.H, f=qp.g, bupper=qp.upper_all, blower=qp.lower_all)
        qp.G_changed = False
        if self._model is not None:
            x, _, exitflag, _ = self._model.solve()
        if exitflag <= 0 and exitflag != DAQP_INFEASIBLE:
            x, _, exitflag, _ = daqp.solve(
                qp.H, qp.g, qp.G, qp.upper_all, qp.lower_all, self._sense, primal_tol=self.PRIMAL_TOL
            )
        self.last_exitflag = int(exitflag)
        if exitflag <= 0 or not all(map(math.isfinite, x.tolist())):  # e.g. NaN data from a wild q
            return None
        return x


class QpsolversSolver:
    """Any ``qpsolvers`` backend by name, with :data:`QPSOLVERS_SETTINGS` for it."""

    def __init__(self, name: str) -> None:
        if name not in qpsolvers.available_solvers:
            raise ValueError(f"QP solver {name!r} is not installed; qpsolvers has {qpsolvers.available_solvers}")
        self.name = name
        self.settings = QPSOLVERS_SETTINGS.get(name, {})

    def solve(self, qp: QuadraticProgram) -> np.ndarray | None:
        G = qp.G if qp.m else None
        h = qp.h if qp.m else None
        problem = qpsolvers.Problem(qp.H, qp.g, G, h, lb=qp.lower, ub=qp.upper)
        solution = qpsolvers.solve_problem(problem, solver=self.name, **self.settings)
        if not solution.found or solution.x is None or not np.all(np.isfinite(solution.x)):
            return None
        return np.clip(solution.x, qp.lower, qp.upper)


def solve_or_none(solver: QPSolver, qp: QuadraticProgram) -> np.ndarray | None:
    """``solver.solve(qp)``, with any exception the solver raises taken as a failed solve.

    The solvers fail in their own ways (quadprog raises ``ValueError`` on inconsistent
    constraints, OSQP raises ``OSQPException`` on crossed bounds, ...); callers such as the
    batched safety filter must turn every failure into a status, never into an exception.
    """
    try:
        return solver.solve(qp)
    except Exception:  # noqa: BLE001 - see the docstring
        return None


def make_solver(name: str, n: int, m: int) -> QPSolver:
    """The solver called ``name`` (one of :data:`SOLVERS`) for ``n`` variables and ``m`` rows."""
    if name == "daqp_direct":
        return DaqpDirect(n, m)
    if name == "osqp_persistent":
        return OSQPWorkspace(n, m)
    if name in SOLVERS:
        return QpsolversSolver(name)
    raise ValueError(f"unknown QP solver {name!r}; choose one of {SOLVERS}")


@dataclass
class IKResult:
    """Solution of one differential-IK step: the command ``u`` (zeros unless solved) and the status."""

    u: np.ndarray
    status: QPStatus


class DifferentialIK:
    """A differential-IK QP over a command space: tasks + limits, solved by name.

    Args:
        robot: the robot model.
        command: the decision variable (e.g. :class:`~.command_space.BaseFrameCommand`).
        tasks: cost terms.
        limits: constraints.
        dt: control period in seconds.
        solver: one of :data:`SOLVERS`.
        damping: Levenberg-Marquardt damping :math:`\\lambda` added to ``H``'s diagonal
            (keeps ``H`` positive definite when the tasks do not).

    Bounds are applied in the order given, except that limits with ``yielding = True``
    (:class:`~.limits.AccelerationLimit`) come last, so they can give way to the others.

    Use :meth:`solve` for one step; :meth:`build_constraints`, :meth:`build_objective` and
    :meth:`solve_built` are the same step in parts (the safety filter checks its reference
    against the constraints before it builds the objective).
    """

    def __init__(
        self,
        robot: RobotModel,
        command: CommandSpace,
        tasks: Sequence[Task],
        limits: Sequence[Limit],
        dt: float,
        solver: str = DEFAULT_SOLVER,
        damping: float = 1e-9,
    ) -> None:
        if damping < 0.0:
            raise ValueError(f"damping must be >= 0, got {damping}")
        self.robot = robot
        self.command = command
        self.tasks = list(tasks)
        # Yielding limits (e.g. a soft acceleration limit) see the bounds of all the others.
        self.limits = [limit for limit in limits if not limit.yielding] + [limit for limit in limits if limit.yielding]
        self.damping = float(damping)
        self.state = KinematicState(robot, command, dt)
        n = command.dim
        m = sum(limit.num_rows for limit in self.limits)
        self.qp = QuadraticProgram(n, m)
        self.solver_name = solver
        self.solver = make_solver(solver, n, m)
        self._row_limits: list[tuple[Limit, np.ndarray, np.ndarray]] = []
        start = 0
        for limit in self.limits:
            if limit.num_rows:
                stop = start + limit.num_rows
                self._row_limits.append((limit, self.qp.G[start:stop], self.qp.h[start:stop]))
                start = stop

    def build_constraints(
        self, q: np.ndarray, u_prev: np.ndarray | None = None, q_limits: np.ndarray | None = None
    ) -> None:
        """Point the state at ``q`` / ``u_prev`` / ``q_limits`` (:class:`~.state.KinematicState`) and rebuild
        bounds and rows."""
        self.state.update(q, u_prev, q_limits)
        qp = self.qp
        qp.reset_bounds()
        for limit in self.limits:
            limit.compute_qp_bounds(self.state, qp.lower, qp.upper)
        for limit, G, h in self._row_limits:
            limit.compute_qp_inequalities(self.state, G, h)
        qp.G_changed = bool(self._row_limits)

    def build_objective(self) -> None:
        """Rebuild ``H`` and ``g`` from the tasks at the current state."""
        self.qp.reset_objective(self.damping)
        for task in self.tasks:
            task.compute_qp_objective(self.state, self.qp.H, self.qp.g)

    def solve_built(self) -> IKResult:
        """Solve the QP as built.

        A failed solve is ``INFEASIBLE`` when the bounds cross or DAQP reports infeasibility,
        ``FAILED`` otherwise; either way ``u = 0``.
        """
        qp = self.qp
        if qp.bounds_crossed():
            # Checked first: some solvers report a "solution" of crossed bounds, others spin on it.
            return IKResult(np.zeros(qp.n), QPStatus.INFEASIBLE)
        u = solve_or_none(self.solver, qp)
        if u is None:
            infeasible = isinstance(self.solver, DaqpDirect) and self.solver.last_exitflag == DAQP_INFEASIBLE
            return IKResult(np.zeros(qp.n), QPStatus.INFEASIBLE if infeasible else QPStatus.FAILED)
        return IKResult(u, QPStatus.SOLVED)

    def solve(self, q: np.ndarray, u_prev: np.ndarray | None = None, q_limits: np.ndarray | None = None) -> IKResult:
        """One differential-IK step at configuration ``q`` (``u_prev``: previous command, for rate
        limits; ``q_limits``: what the position limits read, default ``q``)."""
        self.build_constraints(q, u_prev, q_limits)
        self.build_objective()
        return self.solve_built()
