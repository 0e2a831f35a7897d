"""The grasp detector and the reward terms: squeezing counts as a grasp, pressing does not."""

from __future__ import annotations

import numpy as np

from hybrid_transport.rewards import RewardParameters, compute_rewards, grasping, squeeze_force

PARAMS = RewardParameters()


def pads(left: tuple[float, float, float], right: tuple[float, float, float]) -> np.ndarray:
    """Fingertip forces (1 env, 2 robots, 2 fingers, 3 axes), both robots alike."""
    return np.broadcast_to(np.array([left, right], dtype=float), (1, 2, 2, 3)).copy()


def test_a_squeeze_is_a_grasp_and_its_force_is_the_weaker_pad():
    force = pads((-0.5, 15.0, 1.2), (-0.5, -12.0, 1.2))  # what the scripted controller's pads feel holding 1 kg
    np.testing.assert_allclose(squeeze_force(force), [[12.0, 12.0]])
    assert grasping(force, np.full((1, 2), 0.01), PARAMS).all()


def test_pressing_onto_a_surface_is_not_a_grasp():
    pressed = pads((95.7, 10.9, -96.1), (95.6, -6.4, -96.2))  # a trained policy's press (first DeReCo run)
    assert not grasping(pressed, np.full((1, 2), 0.01), PARAMS).any()
    flat = pads((0.0, 0.0, -20.0), (0.0, 0.0, -20.0))
    assert not grasping(flat, np.full((1, 2), 0.01), PARAMS).any()


def test_one_pad_or_pads_pushed_inward_or_far_from_the_grasp_point_is_not_a_grasp():
    near = np.full((1, 2), 0.01)
    assert not grasping(pads((0.0, 15.0, 0.0), (0.0, 0.0, 0.0)), near, PARAMS).any()
    assert not grasping(pads((0.0, -15.0, 0.0), (0.0, 15.0, 0.0)), near, PARAMS).any()
    assert not grasping(pads((0.0, 15.0, 0.0), (0.0, -15.0, 0.0)), np.full((1, 2), 0.2), PARAMS).any()


def test_team_terms_need_both_robots():
    grasp = np.array([[True, False], [True, True]])
    reward, terms = compute_rewards(np.zeros((2, 2)), grasp, np.full(2, 0.5), np.ones(2), PARAMS)
    np.testing.assert_array_equal(terms["grasp_team"], [[0, 0], [1, 1]])
    np.testing.assert_array_equal(terms["ori"], [[0, 0], [1, 1]])  # level object, only under a team grasp
    np.testing.assert_allclose(reward[1, 0] - reward[0, 1], 4.0 + 7.5 + 3.0)
