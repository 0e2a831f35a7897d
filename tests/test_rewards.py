"""The grasp detector and the reward terms: squeezing counts as a grasp, pressing does not."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_transport.task.rewards import (
    OUTCOMES,
    OutcomeTracker,
    RewardParameters,
    compute_rewards,
    grasping,
    squeeze_force,
)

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
    lifted = np.full(2, 0.1)
    reward, terms = compute_rewards(np.zeros((2, 2)), grasp, np.full(2, 0.5), np.ones(2), lifted, PARAMS)
    np.testing.assert_array_equal(terms["grasp_team"], [[0, 0], [1, 1]])
    np.testing.assert_array_equal(terms["ori"], [[0, 0], [1, 1]])  # level object, only under a team grasp
    np.testing.assert_allclose(reward[1, 0] - reward[0, 1], 4.0 + 7.5 + 3.0)


def test_orientation_pays_nothing_for_an_object_squeezed_on_the_table():
    both = np.ones((1, 2), dtype=bool)
    _, on_table = compute_rewards(np.zeros((1, 2)), both, np.full(1, 0.5), np.ones(1), np.zeros(1), PARAMS)
    _, carried = compute_rewards(np.zeros((1, 2)), both, np.full(1, 0.5), np.ones(1), np.full(1, 0.1), PARAMS)
    assert np.all(on_table["ori"] == 0.0) and np.all(carried["ori"] == 1.0)
    assert np.all(on_table["grasp_team"] == 1.0)


def test_reward_weights_are_settings():
    weights = dict(PARAMS.weights) | {"track": 0.0}
    params = RewardParameters(weights=tuple(weights.items()))
    grasp = np.zeros((1, 2), dtype=bool)
    reward, terms = compute_rewards(np.full((1, 2), 1.0), grasp, np.full(1, 0.1), np.ones(1), np.zeros(1), params)
    np.testing.assert_allclose(reward, 3.0 * terms["reach"])
    with pytest.raises(ValueError, match="weights"):
        RewardParameters(weights=(("reach", 1.0),))


def _outcome(history: list[tuple[float, bool]], final_goal_distance: float = 0.5) -> str:
    """Run the tracker over (height above rest, team grasp) steps and name the outcome."""
    tracker = OutcomeTracker(1, PARAMS)
    for height, team in history:
        tracker.update(np.array([height]), np.array([team]))
    return OUTCOMES[int(tracker.outcome(np.array([final_goal_distance]), 0.1)[0])]


def test_tipping_one_end_up_is_no_lift():
    assert _outcome([(0.0, False)] * 5 + [(0.12, False)] * 30) == "grasp_lift"


def test_a_brief_team_lift_is_no_lift_but_a_held_one_is():
    assert _outcome([(0.1, True)] * (PARAMS.lift_steps - 1) + [(0.0, False)] * 10) == "grasp_lift"
    assert _outcome([(0.1, True)] * PARAMS.lift_steps + [(0.2, True)] * 10) == "transport"


def test_a_drop_in_the_last_steps_is_a_drop():
    """The object is still high when the episode ends, but the team grasp was lost: a drop, not a transport failure."""
    assert _outcome([(0.1, True)] * 20 + [(0.3, False)] * PARAMS.drop_steps) == "drop"
    assert _outcome([(0.1, True)] * 20 + [(0.3, False)] * (PARAMS.drop_steps - 1)) == "transport"


def test_a_deliberate_release_after_the_lift_is_a_drop_and_success_still_counts_at_the_goal():
    released = [(0.1, True)] * 20 + [(0.0, False)] * 10
    assert _outcome(released) == "drop"
    assert _outcome([(0.1, True)] * 20, final_goal_distance=0.05) == "success"
