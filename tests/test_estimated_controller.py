"""The ``estimated`` controller: with a perfect estimate it plays the oracle's episodes exactly; it regrasps when the
estimate moves after contact while the grasp is not holding, and only then; its estimator's checkpoint round-trips;
it trains on training objects only; bad inputs give one clear error."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
import torch

from controllers.estimated import EstimatedController, EstimatedOptions, EstimatedRobot
from controllers.oracle import DESCRIPTION_DIM, GraspDescription, OracleController, describe
from controllers.registry import controller_factory
from controllers.transport_plan import PlanParameters
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.config.schema import InputError
from hybrid_transport.evaluation.episodes import run_episodes
from hybrid_transport.kinematics.robot_model import EE_FRAME, RobotModel
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.sim.scene import HOME_QPOS
from hybrid_transport.task.env import NUM_AGENTS
from hybrid_transport.task.observations import OBS_DIM, OBS_SLICES
from learning.estimator.controller import DEFAULT_CHECKPOINT, LearnedEstimatedController
from learning.estimator.model import DescriptionLSTM, LearnedEstimator, load_estimator, save_estimator
from learning.runs.checkpoints import save_checkpoint

DT = 0.05


class TruthEstimator:
    """A perfect estimator: the true description of every robot from the episode's first step on."""

    def __init__(self) -> None:
        self.truth = np.zeros((0, NUM_AGENTS, DESCRIPTION_DIM))

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if len(self.truth) != num_envs:
            self.truth = np.full((num_envs, NUM_AGENTS, DESCRIPTION_DIM), np.nan)
        self.truth[slice(None) if mask is None else mask] = np.nan  # until told: a late truth would fail loudly

    def prior(self, num_envs: int) -> np.ndarray:
        return self.truth.copy()

    def update(self, obs: np.ndarray) -> np.ndarray:
        return self.truth.copy()


class PerfectlyEstimated(EstimatedController):
    """``estimated`` on :class:`TruthEstimator`, which evaluation tells the object as it tells the oracle."""

    uses_object_knowledge = True

    def __init__(self, dt: float) -> None:
        super().__init__(dt, TruthEstimator())

    def inform(self, knowledge, mask=None) -> None:
        for k in range(len(knowledge)) if mask is None else np.flatnonzero(mask):
            for a in range(NUM_AGENTS):
                self.estimator.truth[k, a] = describe(knowledge[k], a).as_vector()


@pytest.mark.parametrize("object_name", ["triangle", "board", "l_bar"])
def test_a_perfect_estimate_plays_the_oracles_episodes_exactly(object_name):
    """Same records on the same seeds, returns included; three episodes on two environments, so that one
    environment starts an episode mid-run (the masked reset). The triangle's grip is the full force and its carry
    gentle, the board's grasp is at its handles, the L bar's two grasp points differ."""
    scenario = load_scenario(scenarios_dir() / "eval_unseen.toml")
    scenario = scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=2))
    dt = scenario.sim.control_period
    oracle, _ = run_episodes(scenario, lambda: OracleController(dt), object_name, 3, seed=7)
    estimated, _ = run_episodes(scenario, lambda: PerfectlyEstimated(dt), object_name, 3, seed=7)
    assert [r.episode_index for r in oracle] == [0, 0, 1]
    assert estimated == oracle


# ---------------------------------------------------------------- acting on the estimate, one robot


@pytest.fixture()
def robot_model():
    return RobotModel()


def home_observation(robot: RobotModel) -> np.ndarray:
    """A robot at home over a level object 0.25 m ahead and 5 cm below its hand."""
    q = np.zeros(robot.nq)
    q[3:6] = HOME_QPOS[3:6]
    q[6:8] = 0.03
    robot.update(q)
    ee = robot.frame_placement(robot.frame_id(EE_FRAME))
    obs = np.zeros(OBS_DIM)
    obs[OBS_SLICES["arm_joints"]] = q[3:6]
    obs[OBS_SLICES["object_pos_in_ee"]] = ee.rotation.T @ np.array([0.25, 0.0, -0.05])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, ee.rotation.T.ravel())
    obs[OBS_SLICES["object_quat_in_ee"]] = quat
    return obs


PRIOR = GraspDescription(grasp_point=(-0.25, 0.0, 0.008), load=2.9, friction=0.75, tilts=(0.0, 0.0))


def started(robot_model, phase: str) -> EstimatedRobot:
    robot = EstimatedRobot(0, robot_model, DT, PlanParameters(), EstimatedOptions())
    robot.start(PRIOR)
    robot.plan._enter(phase)
    return robot


def confirm_steps() -> int:
    return int(round(EstimatedOptions().confirm_time / DT))


def close_steps() -> int:
    return int(round(PlanParameters().close_time / DT))


def test_an_estimate_that_moves_after_contact_regrasps_there_once_it_lasts(robot_model):
    robot = started(robot_model, "descend")
    inward = dataclasses.replace(PRIOR, grasp_point=(-0.15, 0.0, 0.008))
    obs = home_observation(robot_model)
    for _ in range(confirm_steps() - 1):
        robot.act_estimated(obs, inward)
    assert robot.regrasps == 0  # not yet confirmed
    robot.act_estimated(obs, PRIOR)  # back: the count starts again
    for _ in range(confirm_steps() - 1):
        robot.act_estimated(obs, inward)
    assert robot.regrasps == 0
    robot.act_estimated(obs, inward)
    assert robot.regrasps == 1
    assert robot.plan.params.grasp_offset == inward.grasp_point
    assert robot.plan.params.approach_height == 0.0  # inward: slides in at the grasp height
    assert robot.plan.phase == "approach"

    robot = started(robot_model, "close")
    outward = dataclasses.replace(PRIOR, grasp_point=(-0.35, 0.0, 0.008))
    closed_on_air = obs.copy()
    closed_on_air[OBS_SLICES["fingers_closed"]] = 1.0
    for _ in range(confirm_steps()):
        robot.act_estimated(closed_on_air, outward)
    assert robot.regrasps == 1 and robot.plan.params.grasp_offset == outward.grasp_point
    assert robot.plan.params.approach_height == EstimatedOptions().regrasp_height  # outward: from above


def test_closing_on_air_moves_the_grasp_at_least_a_step_and_never_back_to_air(robot_model):
    step = EstimatedOptions().air_step
    obs = home_observation(robot_model)
    closed_on_air = obs.copy()
    closed_on_air[OBS_SLICES["fingers_closed"]] = 1.0
    # the estimate moved 2 cm inward only (less than replan_distance), and the close ran its time with no squeeze
    # felt: the air close alone moves the hand a step
    robot = started(robot_model, "close")
    near = dataclasses.replace(PRIOR, grasp_point=(-0.23, 0.0, 0.008))
    steps = 0
    while robot.regrasps == 0 and steps < 3 * close_steps():
        robot.act_estimated(closed_on_air, near)
        steps += 1
    assert close_steps() <= steps <= close_steps() + 1  # once the close has run its close_time
    assert robot.regrasps == 1 and robot.failed_reaches == [0.25]
    assert robot.plan.params.grasp_offset == pytest.approx((-(0.25 - step), 0.0, 0.008))
    # the reach rule: towards the estimate by at least a step; never within a step of an air point
    robot.failed_reaches = [0.243, 0.156]
    assert robot.air_regrasp_reach(0.156, 0.14) == pytest.approx(0.156 - step)
    assert robot.air_regrasp_reach(0.156, 0.242) == pytest.approx(0.156 - step)  # pulled back out: refused
    assert robot.air_regrasp_reach(0.156, 0.05) == pytest.approx(0.05)
    robot.failed_reaches = [0.25]
    assert robot.air_regrasp_reach(0.25, 0.31) == pytest.approx(0.31)  # outwards, where the estimate says
    assert robot.air_regrasp_reach(0.25, 0.26) == pytest.approx(0.25 + step)  # at least a step, outwards


def test_a_grasp_that_holds_is_kept_whatever_the_estimate(robot_model):
    """Closing with the fingers stopped on something (not closed): the pads hold the object, no regrasp."""
    robot = started(robot_model, "close")
    squeezed = home_observation(robot_model)
    squeezed[OBS_SLICES["force_ternary"].start + 1] = 1.0  # the left pad pushed open: the squeeze of a hold
    robot.act_estimated(squeezed, PRIOR)
    for _ in range(close_steps() + 2 * confirm_steps()):
        robot.act_estimated(home_observation(robot_model), dataclasses.replace(PRIOR, grasp_point=(-0.35, 0.0, 0.008)))
    assert robot.regrasps == 0 and robot.plan.params.grasp_offset == PRIOR.grasp_point


def test_small_moves_before_contact_or_while_carrying_keep_the_grasp_point(robot_model):
    obs = home_observation(robot_model)
    far = dataclasses.replace(PRIOR, grasp_point=(-0.15, 0.0, 0.008))
    near = dataclasses.replace(PRIOR, grasp_point=(-0.23, 0.0, 0.008))  # 2 cm < replan_distance
    for phase, estimate in [("approach", far), ("carry", far), ("descend", near)]:
        robot = started(robot_model, phase)
        for _ in range(2 * confirm_steps()):
            robot.act_estimated(obs, estimate)
        assert robot.regrasps == 0, phase
        assert robot.plan.params.grasp_offset == PRIOR.grasp_point, phase


def test_the_grip_rises_with_the_estimated_load_and_never_relaxes(robot_model):
    obs = home_observation(robot_model)
    robot = started(robot_model, "carry")
    first_grip = robot.plan.params.grip
    heavy = dataclasses.replace(PRIOR, load=5.0, friction=0.5)
    robot.act_estimated(obs, heavy)
    assert robot.plan.params.grip == robot.plan_for(heavy).grip > first_grip
    robot.act_estimated(obs, PRIOR)
    assert robot.plan.params.grip == robot.plan_for(heavy).grip


def test_the_controller_refuses_an_estimate_of_the_wrong_shape():
    class Wrong(TruthEstimator):
        def prior(self, num_envs):
            return np.zeros((num_envs, NUM_AGENTS, DESCRIPTION_DIM - 1))

    controller = EstimatedController(DT, Wrong())
    controller.reset(1)
    with pytest.raises(ValueError, match=r"estimator's prior must be \(1, 2, 7\)"):
        controller.act(np.zeros((1, NUM_AGENTS, OBS_DIM)))


# ---------------------------------------------------------------- the estimator and its checkpoint


def trained_looking_model(hidden: int = 8) -> DescriptionLSTM:
    torch.manual_seed(0)
    model = DescriptionLSTM(hidden=hidden)
    rng = np.random.default_rng(0)
    model.set_statistics(rng.normal(size=(50, OBS_DIM)), rng.normal(size=(50, DESCRIPTION_DIM)))
    return model


def test_the_estimator_checkpoint_round_trips(tmp_path):
    model = trained_looking_model()
    path = save_estimator(tmp_path / "estimator.pt", model, {"episodes": 3})
    torch.load(path, weights_only=True)  # plain data only
    loaded, training = load_estimator(path)
    assert training == {"episodes": 3}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    obs = torch.randn(4, 5, OBS_DIM)
    assert torch.equal(model(obs)[0], loaded(obs)[0])


def test_the_learned_estimator_starts_at_the_prior_and_keeps_robots_apart():
    """One row per robot: a robot's estimate does not change with its partner's observations; a masked reset
    zeroes only that environment's state."""
    model = trained_looking_model()
    estimator = LearnedEstimator(model)
    estimator.reset(2)
    np.testing.assert_array_equal(estimator.prior(2)[1, 0], model.target_mean.numpy())
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(2, NUM_AGENTS, OBS_DIM))
    first = estimator.update(obs)
    other = obs.copy()
    other[:, 1] = rng.normal(size=(2, OBS_DIM))
    estimator.reset(2)
    np.testing.assert_array_equal(estimator.update(other)[:, 0], first[:, 0])
    estimator.reset(2)
    estimator.update(obs)
    estimator.reset(2, np.array([True, False]))
    again = estimator.update(obs)
    np.testing.assert_allclose(again[0], first[0], rtol=1e-6)  # env 0 restarted from zero
    assert not np.allclose(again[1], first[1])  # env 1 kept its history


def test_bad_estimator_checkpoints_are_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_estimator(tmp_path / "missing.pt")
    save_checkpoint(tmp_path / "other.pt", {"kind": "policy"})
    with pytest.raises(ValueError, match="is not a grasp-description estimator"):
        load_estimator(tmp_path / "other.pt")
    path = save_estimator(tmp_path / "estimator.pt", trained_looking_model(hidden=8), {})
    state = torch.load(path, weights_only=True)
    save_checkpoint(tmp_path / "resized.pt", {**{k: v for k, v in state.items() if k != "format"}, "hidden": 16})
    with pytest.raises(ValueError, match=r"weights do not fit an estimator of hidden size 16") as error:
        load_estimator(tmp_path / "resized.pt")
    assert "\n" not in str(error.value)

    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    with pytest.raises(InputError, match="controller 'estimated'.*does not exist"):
        controller_factory("estimated", scenario, {"checkpoint": str(tmp_path / "missing.pt")})


def test_the_registry_builds_estimated_with_the_shipped_estimator():
    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    controller = controller_factory("estimated", scenario)()
    assert isinstance(controller, LearnedEstimatedController) and controller.name == "estimated"
    assert DEFAULT_CHECKPOINT.is_file()
    scenarios = controller.training["training_scenarios"]
    assert "scenarios/train.toml" in scenarios and "scenarios/train_procedural.toml" in scenarios
    assert not any("eval" in name or "real_robot" in name for name in scenarios)


def test_the_estimator_trains_on_training_objects_only():
    from learning.estimator.train import TRAINING_SCENARIOS

    for path in TRAINING_SCENARIOS:
        scenario = load_scenario(path)
        assert {scenario.catalog[name].split for name in scenario.objects.names} == {"seen"}, path
