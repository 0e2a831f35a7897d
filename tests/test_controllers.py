"""Model-based controllers: a scripted episode succeeds, the MPC plan respects its bounds, decentralization."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.mpc import STATE_JOINTS, MPCController, TrackingMPC
from controllers.oracle import OracleController
from controllers.random_policy import RandomController
from controllers.registry import controller_factory
from controllers.scripted import ScriptedController
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.episodes import run_episodes
from hybrid_transport.kinematics import BaseFrameCommand, RobotModel
from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL_WORLD_ALIGNED
from hybrid_transport.paths import scenarios_dir


@pytest.fixture(scope="module")
def seen():
    """Overrides conftest's ``seen``: eval_seen.toml as shipped (its own number of environments, not 2)."""
    return load_scenario(scenarios_dir() / "eval_seen.toml")


@pytest.mark.parametrize("object_name", ["bar", "cylinder"])
def test_scripted_episode_on_a_seen_object_succeeds(seen, object_name):
    records, _ = run_episodes(seen, lambda: ScriptedController(seen.sim.control_period), object_name, 2, seed=21)
    assert [r.outcome for r in records] == ["success", "success"]
    assert all(r.final_error_m < 0.1 for r in records)


def test_the_board_needs_object_knowledge(seen):
    """The board is too wide to pinch except at its handles: the blind grasp point never lifts it, the oracle's does."""
    blind, _ = run_episodes(seen, lambda: ScriptedController(seen.sim.control_period), "board", 2, seed=21)
    aware, _ = run_episodes(seen, lambda: OracleController(seen.sim.control_period), "board", 2, seed=21)
    assert [r.outcome for r in blind] == ["grasp_lift", "grasp_lift"]
    assert [r.outcome for r in aware] == ["success", "success"]


def test_oracle_grips_harder_and_lifts_gentler_for_a_heavy_slippery_triangle(catalog):
    """Its grip follows the grasp's need (tilted flanks, weight share, friction); the blind plan's never changes."""
    from controllers.oracle import OracleOptions, OracleRobot, describe
    from controllers.transport_plan import PlanParameters
    from hybrid_transport.sim.scene import unit_mass_properties
    from hybrid_transport.task.env_api import ObjectKnowledge

    spec = catalog["triangle"]
    options = OracleOptions(grip_safety=2.5, min_grip=0.6, gentle_margin=1.5, gentle_speed=0.07)
    robot = OracleRobot(0, RobotModel(), 0.05, PlanParameters(), options)

    def plan(mass, friction):
        knowledge = ObjectKnowledge(spec, spec.grasp_points, unit_mass_properties(spec)[1], mass, friction)
        return robot.plan_for(describe(knowledge, 0))

    light, heavy = plan(0.2, 1.0), plan(1.0, 0.5)
    assert light.grip == 0.6 and heavy.grip == 1.0
    assert heavy.carry_speed < light.carry_speed
    assert light.grasp_offset == tuple(spec.grasp_points[0])


def test_mpc_episode_on_a_seen_object_succeeds(seen):
    records, _ = run_episodes(seen, lambda: MPCController(seen.sim.control_period), "cylinder", 2, seed=22)
    assert [r.outcome for r in records] == ["success", "success"]


def test_mpc_plan_respects_its_bounds():
    robot = RobotModel()
    command = BaseFrameCommand(robot)
    mpc = TrackingMPC(robot, 0.05)
    ee = robot.frame_id(EE_FRAME)
    joints = [robot.joint_index(n) for n in STATE_JOINTS]
    rng = np.random.default_rng(4)
    for _ in range(40):
        q = robot.random_configuration(rng, margin=0.03)
        q[:3] = 0.0
        q[5] = np.clip(-np.pi - q[4], robot.q_lower[5] + 0.03, robot.q_upper[5] - 0.03)  # hand (nearly) down
        robot.update(q)
        jac = robot.frame_jacobian(ee, LOCAL_WORLD_ALIGNED)[:3] @ command.selection(q)
        p0 = robot.frame_placement(ee).translation.copy()
        target = p0 + rng.normal(0.0, 0.3, 3)  # often unreachable within the horizon: bounds bind
        plan = mpc.solve(q[joints], p0, jac, np.zeros(5), np.repeat(target[:, None], 10, axis=1))
        steps = np.column_stack([np.zeros(5), plan])
        assert np.all(np.abs(plan) <= mpc.u_max[:, None] + 1e-4)
        assert np.all(np.abs(np.diff(steps, axis=1)) <= mpc.a_max[:, None] * mpc.dt + 1e-4)
        # From a start at rest inside the margin the joint limits hold without using the slack.
        x = q[joints][:, None] + np.cumsum(plan, axis=1) * mpc.dt
        assert np.all(x[2:] >= mpc.x_lo[2:, None] - 1e-4) and np.all(x[2:] <= mpc.x_hi[2:, None] + 1e-4)
        # The plan brings the (linearized) end-effector closer to the target by the horizon's end.
        planned_end = p0 + jac @ (x[:, -1] - q[joints])
        assert np.linalg.norm(target - planned_end) < np.linalg.norm(target - p0)


def test_decentralized_controller_sees_only_its_own_observation(seen):
    """Changing robot 1's observation must not change robot 0's command."""
    controller = ScriptedController(seen.sim.control_period)
    controller.reset(1)
    obs = np.zeros((1, 2, 27))
    obs[0, :, 6:9] = (0.45, -1.3, -1.84)
    obs[0, :, 14:21] = (0.0, 0.0, 0.3, 0.0, 0.0, 1.0, 0.0)
    first = controller.act(obs)
    controller.reset(1)
    obs[0, 1, 11:14] = (5.0, 5.0, 5.0)
    obs[0, 1, 14:17] = (0.1, 0.2, 0.3)
    second = controller.act(obs)
    np.testing.assert_array_equal(first[0, 0], second[0, 0])
    assert not np.array_equal(first[0, 1], second[0, 1])


def test_registry_refuses_unknown_names_and_options(seen):
    with pytest.raises(ValueError, match="'teleop' is not a controller"):
        controller_factory("teleop", seen)
    with pytest.raises(ValueError, match="unknown scenario key 'controller.options_for.random.speed'"):
        controller_factory("random", seen, {"speed": 3})
    with pytest.raises(ValueError, match="checkpoint"):
        controller_factory("policy", seen, {})


def test_random_controller_is_seeded_and_bounded():
    a, b = RandomController(seed=3), RandomController(seed=3)
    a.reset(2)
    b.reset(2)
    obs = np.zeros((2, 2, 27))
    for _ in range(5):
        x, y = a.act(obs), b.act(obs)
    assert np.array_equal(x, y) and np.all(np.abs(x) <= 1)
