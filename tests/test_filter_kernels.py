"""The compiled safety filter (numba kernels) against the numpy reference path: the same statuses and commands
to 1e-9 on recorded environment states, the same box-QP solutions, and the same environment rollouts.

``python tests/test_filter_kernels.py`` regenerates ``tests/data/filter_states.npz`` (the filter's inputs as
the environment handed them to it, recorded from scripted and oracle episodes)."""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
import pytest

from hybrid_transport.config.scenario import Scenario, load_scenario
from hybrid_transport.kinematics import kernels
from hybrid_transport.kinematics.robot_model import RobotModel
from hybrid_transport.kinematics.safety_filter import (
    TOLERANCE,
    FilterStatus,
    HalfSpaceConfig,
    SafetyFilter,
    SafetyFilterConfig,
    solve_box_qp,
)
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.observations import OBS_SLICES

RECORDED_STATES = Path(__file__).parent / "data" / "filter_states.npz"
#: (case, scenario file, controller, keep-out option): the recorded episodes.
CASES = (
    ("train_scripted", "train.toml", "scripted", False),
    ("train_oracle", "train.toml", "oracle", False),
    ("quickstart_scripted", "quickstart.toml", "scripted", False),
    ("quickstart_oracle", "quickstart.toml", "oracle", False),
    ("train_scripted_keep_out", "train.toml", "scripted", True),
)
INPUTS = ("q", "u_ref", "u_prev", "half_space_offsets", "position_targets", "keep_out_points")


def _scenario(file: str, keep_out: bool = False, backend: str | None = None, num_envs: int = 4) -> Scenario:
    """A shipped scenario with ``num_envs`` environments, one thread, optionally the keep-out row and a backend."""
    scenario = load_scenario(scenarios_dir() / file)
    scenario = scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=num_envs, threads=1))
    options = dict(scenario.safety_filter.options)
    if keep_out:
        options["keep_out"] = {"distance": 0.6}
    if backend is not None:
        options["backend"] = backend
    return scenario.replace(safety_filter=dataclasses.replace(scenario.safety_filter, options=options))


def _record_inputs(recorded: list, every: int, step: list, original, q, u_ref, u_prev=None, **kwargs):
    """``filter_batch`` that keeps its inputs (``INPUTS``, NaN for those not given) at every ``every``-th call."""
    if step[0] % every == 0:
        given = [kwargs.get(name) for name in INPUTS[3:]]
        recorded.append(
            (q.copy(), u_ref.copy(), u_prev.copy(),
             *(np.full((len(q), *shape), np.nan) if a is None else np.array(a, dtype=float)
               for a, shape in zip(given, [(), (3,), (3,)])))
        )
    step[0] += 1
    return original(q, u_ref, u_prev, **kwargs)


def record_filter_states(steps: int = 160, every: int = 5) -> dict[str, np.ndarray]:
    """The safety filter's inputs (``INPUTS``; NaN where the environment gave none) at every ``every``-th control
    step of ``steps``, 4 environments (8 robots), seed 5, for each of ``CASES``."""
    from controllers.registry import controller_factory
    from hybrid_transport.evaluation.episodes import controller_commands, tell_object_knowledge

    arrays: dict[str, np.ndarray] = {}
    for case, file, driver, keep_out in CASES:
        scenario = _scenario(file, keep_out)
        recorded: list[tuple[np.ndarray, ...]] = []
        controller = controller_factory(driver, scenario, {})()
        with TransportEnv(scenario) as env:
            env.safety.filter_batch = functools.partial(_record_inputs, recorded, every, [0], env.safety.filter_batch)
            out = env.reset(seed=5)
            controller.reset(env.num_envs)
            tell_object_knowledge(controller, env, None)
            for _ in range(steps):
                out = env.step(controller_commands(controller, out))
                if out.done.any():
                    controller.reset(env.num_envs, out.done)
                    tell_object_knowledge(controller, env, out.done)
        for k, name in enumerate(INPUTS):
            arrays[f"{case}/{name}"] = np.concatenate([r[k] for r in recorded])
    return arrays


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(RECORDED_STATES) as data:
        return dict(data)


def _filters(robot: RobotModel, file: str, keep_out: bool) -> tuple[SafetyFilter, SafetyFilter]:
    """The scenario's filter by the numpy and by the compiled backend."""
    filters = []
    for backend in ("numpy", "compiled"):
        scenario = _scenario(file, keep_out, backend)
        filters.append(SafetyFilter(robot, dt=scenario.sim.control_period, config=scenario.safety_filter_config()))
    return filters[0], filters[1]


def _none_if_nan(a: np.ndarray) -> np.ndarray | None:
    return None if np.all(np.isnan(a)) else a


def test_compiled_filter_equals_the_numpy_path_on_recorded_environment_states(robot, recorded) -> None:
    """>= 1,000 recorded robot-states of scripted and oracle episodes (train, quickstart, train with the keep-out
    row): the compiled batch and single-robot calls give the numpy path's status and intervention flag exactly
    and its command to 1e-9."""
    compared = intervened = solved = 0
    for case, file, _, keep_out in CASES:
        reference, compiled = _filters(robot, file, keep_out)
        q, u_ref, u_prev, offsets, targets, points = (recorded[f"{case}/{name}"] for name in INPUTS)
        kwargs = {"half_space_offsets": _none_if_nan(offsets), "position_targets": targets,
                  "keep_out_points": _none_if_nan(points)}
        expected = reference.filter_batch(q, u_ref, u_prev, **kwargs)
        for batch in (slice(None), slice(0, 8), slice(8, 9)):  # the whole record, one step's robots, one robot
            got = compiled.filter_batch(q[batch], u_ref[batch], u_prev[batch],
                                        **{k: None if v is None else v[batch] for k, v in kwargs.items()})
            np.testing.assert_array_equal(got.status, expected.status[batch], err_msg=case)
            np.testing.assert_array_equal(got.intervened, expected.intervened[batch], err_msg=case)
            np.testing.assert_allclose(got.u, expected.u[batch], rtol=0.0, atol=1e-9, err_msg=case)
        for i in range(0, len(q), 3):
            single = compiled.filter(
                q[i], u_ref[i], u_prev[i], half_space_offset=None if np.isnan(offsets[i]) else offsets[i],
                position_targets=targets[i], keep_out_point=None if np.isnan(points[i]).all() else points[i],
            )
            assert single.status == expected.status[i] and single.intervened == expected.intervened[i], (case, i)
            np.testing.assert_allclose(single.u, expected.u[i], rtol=0.0, atol=1e-9, err_msg=case)
        compared += len(q)
        intervened += int(np.count_nonzero(expected.intervened))
        solved += int(np.count_nonzero(np.max(np.abs(expected.u - u_ref), axis=1) > TOLERANCE))
    assert compared >= 1000
    assert solved >= 100  # the QP was active in a good share of them, not only pass-through


def test_compiled_box_qp_equals_the_numpy_solver_and_meets_the_kkt_conditions() -> None:
    rng = np.random.default_rng(3)
    M, n = 400, 5
    A = rng.standard_normal((M, n + 1, n))
    H = np.swapaxes(A, 1, 2) @ A + 0.01 * np.eye(n)
    r = rng.uniform(-2.0, 2.0, (M, n))
    lower = rng.uniform(-1.0, 0.0, (M, n))
    upper = lower + rng.uniform(0.0, 1.5, (M, n))
    expected, settled_expected = solve_box_qp(H, r, lower, upper)
    u, settled = kernels.solve_box_qp(H, r, lower, upper, 12)
    np.testing.assert_array_equal(settled, settled_expected)
    assert settled.mean() > 0.95
    np.testing.assert_allclose(u[settled], expected[settled], rtol=0.0, atol=1e-9)
    # KKT: inside the box; the gradient H (u - r) vanishes on free components and points outwards at the bounds.
    grad = (H @ (u - r)[:, :, None])[:, :, 0]
    at_lower, at_upper = np.isclose(u, lower, atol=1e-12), np.isclose(u, upper, atol=1e-12)
    free = ~at_lower & ~at_upper
    assert np.all((u >= lower) & (u <= upper))
    assert np.all(np.abs(grad[settled][free[settled]]) < 1e-9)
    assert np.all(grad[settled][at_lower[settled] & ~at_upper[settled]] >= -1e-9)
    assert np.all(grad[settled][at_upper[settled] & ~at_lower[settled]] <= 1e-9)


def test_kernel_status_codes_are_the_filter_statuses() -> None:
    assert kernels.STATUS_OK == FilterStatus.OK
    assert kernels.STATUS_INVALID_REFERENCE == FilterStatus.INVALID_REFERENCE
    assert kernels.STATUS_INVALID_STATE == FilterStatus.INVALID_STATE
    assert min(kernels.PENDING_BOX, kernels.PENDING_LADDER, kernels.REJECTED_INPUT) < 0


def test_an_unknown_backend_is_refused() -> None:
    with pytest.raises(ValueError, match="backend must be one of"):
        SafetyFilterConfig(backend="fortran")


def test_pack_gives_back_each_field() -> None:
    floats, ints = kernels.pack([np.arange(3.0), np.eye(2), [7.5]], [[4, 5], np.zeros((0,)), [[1, 2], [3, 4]]])
    n = ints[0]
    assert n == 3
    np.testing.assert_array_equal(floats[ints[1] : ints[2]], [0.0, 1.0, 2.0])
    np.testing.assert_array_equal(floats[ints[2] : ints[3]], [1.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(floats[ints[3] : ints[4]], [7.5])
    np.testing.assert_array_equal(ints[ints[n + 2] : ints[n + 3]], [4, 5])
    assert ints[n + 3] == ints[n + 4]
    np.testing.assert_array_equal(ints[ints[n + 4] : ints[n + 5]], [1, 2, 3, 4])


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_the_ladder_rows_agree_between_backends(robot: RobotModel, backend: str) -> None:
    """The rows the kernel leaves pending (general QP, softened and relaxed rungs) end as on the numpy path."""
    config = SafetyFilterConfig(half_space=HalfSpaceConfig(offset=0.35), position_margin=0.02, backend=backend)
    sf = SafetyFilter(robot, dt=0.05, config=config)
    reference = SafetyFilter(robot, dt=0.05, config=dataclasses.replace(config, backend="numpy"))
    rng = np.random.default_rng(11)
    q = np.array([robot.random_configuration(rng, margin=0.01) for _ in range(300)])
    u_prev = rng.uniform(-1.0, 1.0, (300, 5)) * [0.22, 0.22, 0.2, 1.2, 1.5]
    u_ref = rng.uniform(-1.3, 1.3, (300, 5)) * [0.22, 0.22, 0.2, 1.2, 1.5]
    offsets = rng.uniform(0.0, 0.9, 300)  # from far below the hand to above its lowest corners
    expected = reference.filter_batch(q, u_ref, u_prev, half_space_offsets=offsets)
    got = sf.filter_batch(q, u_ref, u_prev, half_space_offsets=offsets)
    assert {FilterStatus.OK, FilterStatus.SOFTENED, FilterStatus.ACCELERATION_RELAXED} <= set(expected.status.tolist())
    np.testing.assert_array_equal(got.status, expected.status)
    np.testing.assert_allclose(got.u, expected.u, rtol=0.0, atol=1e-9)
    for i in range(0, 300, 7):
        single = sf.filter(q[i], u_ref[i], u_prev[i], half_space_offset=offsets[i])
        assert single.status == expected.status[i]
        np.testing.assert_allclose(single.u, expected.u[i], rtol=0.0, atol=1e-9)
    assert sf.counters.calls == 300 + len(range(0, 300, 7))


def test_the_single_call_refuses_non_finite_optional_inputs(robot: RobotModel) -> None:
    from hybrid_transport.kinematics.safety_filter import KeepOutConfig

    sf = SafetyFilter(robot, dt=0.05, config=SafetyFilterConfig(keep_out=KeepOutConfig()))
    q, u = np.array([0.1, -0.2, 0.3, 0.35, -1.3, -0.3, 0.02, 0.02]), np.zeros(5)
    with pytest.raises(ValueError, match="position_targets must be finite"):
        sf.filter(q, u, u, position_targets=np.array([0.1, np.nan, 0.0]))
    with pytest.raises(ValueError, match="keep_out_point must be finite"):
        sf.filter(q, u, u, keep_out_point=np.array([np.inf, 0.0, 0.0]))
    with pytest.raises(ValueError, match="half_space_offset must be finite"):
        sf.filter(q, u, u, half_space_offset=np.nan)
    assert sf.counters.calls == 0
    # the batch takes such rows as "none given" (the measured joints, no keep-out row)
    batch = sf.filter_batch(q[None], u[None], u[None], position_targets=np.full((1, 3), np.nan),
                            keep_out_points=np.full((1, 3), np.nan))
    single = sf.filter(q, u, u)
    assert batch.status[0] == single.status == FilterStatus.OK
    np.testing.assert_array_equal(batch.u[0], single.u)


def _rollout(file: str, backend: str, steps: int) -> dict[str, np.ndarray]:
    """Observations, rewards, goal distances and filter statuses of the scripted controller, 2 environments, seed 11."""
    from controllers.registry import controller_factory

    scenario = _scenario(file, backend=backend, num_envs=2)
    controller = controller_factory("scripted", scenario, {})()
    with TransportEnv(scenario) as env:
        out = env.reset(seed=11)
        controller.reset(2)
        arrays: dict[str, list] = {"obs": [out.obs], "reward": [], "goal_distance": [], "filter_status": []}
        for _ in range(steps):
            out = env.step(controller.act(out.obs))
            arrays["obs"].append(out.obs)
            arrays["reward"].append(out.reward)
            arrays["goal_distance"].append(out.info["goal_distance"])
            arrays["filter_status"].append(out.info["filter_status"])
    return {key: np.array(value) for key, value in arrays.items()}


def _assert_close(actual: np.ndarray, desired: np.ndarray, atol: float, name: str) -> None:
    """``|actual - desired| <= atol``, or one float32 step apart for float32 arrays (two float64 values closer than
    ``atol`` can round to neighbouring float32 numbers)."""
    difference = np.abs(actual.astype(np.float64) - desired.astype(np.float64))
    allowed = np.full(desired.shape, atol)
    if desired.dtype == np.float32:
        allowed = np.maximum(allowed, np.spacing(np.abs(desired)).astype(np.float64))
    assert np.all(difference <= allowed), (name, float(difference.max()), int(np.count_nonzero(difference > atol)))


@pytest.mark.parametrize("file", ["quickstart.toml", "train.toml"])
def test_environment_rollouts_are_the_same_with_either_backend(file: str) -> None:
    """100 steps of the scripted controller: the discrete signals (finger bits, ternary force, filter status)
    exactly, goal distances (float64) to 1e-12, rewards (float32) to 1e-12 or one float32 step, the other
    observations (float32) to 1e-10.

    The backends' commands differ by rounding (up to ~1e-15: numpy's matrix products, LAPACK's solves and
    numpy's sin/cos round differently from the kernel's loops), and the contacts amplify that: on train.toml
    the goal distances end 3e-13 apart and a few float32 observation entries (previous action, the object's
    orientation component near zero) up to 1.5e-11. The floor is the physics', not the kernel's: multiplying
    the numpy path's own solved commands by ``1 + 2**-52`` moves the same observations by up to 2.9e-11 and
    the goal distances by 8.7e-13 (measured when this test was written)."""
    reference, compiled = _rollout(file, "numpy", 100), _rollout(file, "compiled", 100)
    discrete = np.r_[OBS_SLICES["fingers_closed"], OBS_SLICES["force_ternary"]]
    np.testing.assert_array_equal(compiled["obs"][..., discrete], reference["obs"][..., discrete])
    np.testing.assert_array_equal(compiled["filter_status"], reference["filter_status"])
    _assert_close(compiled["goal_distance"], reference["goal_distance"], 1e-12, "goal_distance")
    _assert_close(compiled["reward"], reference["reward"], 1e-12, "reward")
    _assert_close(compiled["obs"], reference["obs"], 1e-10, "obs")


if __name__ == "__main__":
    np.savez_compressed(RECORDED_STATES, **record_filter_states())
    print(f"wrote {RECORDED_STATES}")
