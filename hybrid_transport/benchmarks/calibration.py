"""Calibration workloads: fixed jobs timed in the same run as a benchmark, so that its figures can be read as
ratios on a machine whose speed varies from one minute to the next.

These machines are noisy (the same raw ``mujoco.rollout`` has measured 2.1k to 10k env-steps/s on one day), so a
benchmark reports its figure beside a calibration measured in the same process, and a target is judged by the
ratio. Two workloads, each with no code of the project's own in its timed loop:

* :func:`raw_rollout_steps_per_s`: ``mujoco.rollout`` alone on an environment's models, batch, substeps and
  threads, zero controls: the physics ceiling of that environment (environment steps per second);
* :func:`reference_qp_solve_us`: the median time of one solve of a fixed, seeded dense QP (``n = 20`` variables,
  ``m = 40`` inequality rows, box bounds) with DAQP through ``qpsolvers``: the scale of one small QP solve, for
  the benchmarks that time QP-based controllers.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from mujoco import rollout

if TYPE_CHECKING:
    from hybrid_transport.task.env import TransportEnv


def raw_rollout_steps_per_s(env: TransportEnv, steps: int) -> float:
    """``mujoco.rollout`` alone: the environment's models, batch, substeps and threads, zero controls, from its
    current state; environment steps per second over ``steps`` control periods (one warm-up period first)."""
    model = env.scene.model
    control = np.zeros((env.num_envs, env.substeps, model.nu))
    state = np.zeros((env.num_envs, env.substeps, env._nstate))
    sensors = np.zeros((env.num_envs, env.substeps, model.nsensordata))
    initial = env._state.copy()
    datas = [mujoco.MjData(model) for _ in range(len(env._thread_data))]
    with rollout.Rollout(nthread=len(datas)) as runner:
        def once(start: np.ndarray) -> np.ndarray:
            runner.rollout(env.models, datas, start, control, nstep=env.substeps,
                           control_spec=mujoco.mjtState.mjSTATE_CTRL, skip_checks=True,
                           state=state, sensordata=sensors)
            return state[:, -1].copy()

        current = once(initial)
        begin = time.perf_counter()
        for _ in range(steps):
            current = once(current)
        elapsed = time.perf_counter() - begin
    return env.num_envs * steps / elapsed


def reference_qp(seed: int = 0, n: int = 20, m: int = 40) -> dict[str, np.ndarray]:
    """A fixed, feasible, strictly convex QP ``min 1/2 x'Px + q'x  s.t.  Gx <= h, lb <= x <= ub`` (seeded)."""
    rng = np.random.default_rng(seed)
    factor = rng.standard_normal((n, n))
    return {
        "P": factor @ factor.T + n * np.eye(n),
        "q": rng.standard_normal(n),
        "G": rng.standard_normal((m, n)),
        "h": rng.uniform(0.5, 1.5, m),  # x = 0 is feasible
        "lb": -np.ones(n),
        "ub": np.ones(n),
    }


def reference_qp_solve_us(solves: int = 2000, solver: str = "daqp") -> float:
    """Median microseconds of one solve of :func:`reference_qp` (after 20 warm-up solves)."""
    from qpsolvers import solve_qp

    problem = reference_qp()
    times = []
    for k in range(solves + 20):
        begin = time.perf_counter()
        x = solve_qp(**problem, solver=solver)
        if k >= 20:
            times.append(time.perf_counter() - begin)
    if x is None:
        raise RuntimeError(f"the calibration QP was not solved by {solver}")
    return float(np.median(times) * 1e6)
