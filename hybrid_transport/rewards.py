"""The paper's reward, with documented functional forms, and the episode outcome taxonomy.

Robot i's reward (weights from the paper)::

    r_i = 3.0 r_reach + 4.0 r_grasp + 7.5 r_grasp_team + 20 r_track + 3.0 r_ori

The paper gives only the meaning of each term; the forms below are ours, smooth where a
gradient of progress matters and bounded in [0, 1]:

* ``r_reach = 1 - tanh(d_reach / 0.1)``, ``d_reach = ||p_ee - p_grasp_i||``: robot i's end-effector
  to its grasp point. Reaching within 2 cm gives 0.8 of the term.
* ``r_grasp = 1`` while robot i grasps: its fingertips *squeeze*, i.e. the force on each pad along the
  gripper's closing axis points outward (something between the fingers pushes them apart) by more than
  ``contact_force`` newtons, ``min(F_left . y, -F_right . y) > contact_force`` with y the hand's opening
  direction of the left finger, the squeeze is at least ``squeeze_share`` of each pad's force magnitude
  (the force lies within 60 degrees of the closing axis), and its end-effector is within ``grasp_radius``
  of its grasp point; else 0. A pad pressed onto the object's top or the table feels force along the hand
  axis, not across it, so pressing earns nothing. An earlier form, "both pads feel more than
  ``contact_force`` in magnitude", was exploited that way by trained policies: the first DeReCo run's
  stage-1 policy "grasped" in 32 % of its robot-steps (16 deterministic episodes), every one of them a
  press of about 100 N along the hand axis with the fingers open; none passes the squeeze test.
  Holding a 1 kg object, the scripted controller's pads feel 15 N of squeeze and about 1.5 N along the other
  axes.
* ``r_grasp_team = 1`` while both robots grasp; else 0.
* ``r_track = 1 - tanh(d_goal / 0.3)``, ``d_goal = ||p_obj - p_goal||``: dense from the start of an
  episode (the object starts 0.4 to 0.6 m from the goal, where the term is 0.8 to 0.9 of the way down),
  so every centimetre of transport shows in the reward.
* ``r_ori = grasp_team * exp(-theta / 0.2)``, ``theta = arccos(z_obj . z_world)``: the object stays
  level while it is carried (given only during a team grasp, so a resting object earns nothing).

Episode outcomes (decided from the episode's history, at its end):

* success: ``d_goal < success_radius`` at the end of the episode;
* ``grasp_lift`` failure: the object was never lifted (never ``lift_height`` above its rest height);
* ``drop`` failure: it was lifted, then fell back below the lift height while no team grasp held it;
* ``transport`` failure: lifted, not dropped, but farther than ``success_radius`` from the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REWARD_WEIGHTS = {"reach": 3.0, "grasp": 4.0, "grasp_team": 7.5, "track": 20.0, "ori": 3.0}
OUTCOMES = ("success", "grasp_lift", "drop", "transport")
OUTCOME_CODE = {name: code for code, name in enumerate(OUTCOMES)}


@dataclass(frozen=True)
class RewardParameters:
    reach_scale: float = 0.1
    track_scale: float = 0.3
    tilt_scale: float = 0.2
    contact_force: float = 1.0
    squeeze_share: float = 0.5
    grasp_radius: float = 0.05


#: index of the gripper's closing axis in the fingertip force (the pads' frame y: the left finger opens along +y)
SQUEEZE_AXIS = 1


def squeeze_force(fingertip_force: np.ndarray) -> np.ndarray:
    """(N, 2) newtons: how hard each robot's pads are pushed apart, ``min(F_left . y, -F_right . y)``.

    ``fingertip_force`` is (N, 2, 2, 3): env, robot, finger (left, right), axis; forces on the pads in the
    pads' frame (the hand's orientation).
    """
    return np.minimum(fingertip_force[..., 0, SQUEEZE_AXIS], -fingertip_force[..., 1, SQUEEZE_AXIS])


def grasping(fingertip_force: np.ndarray, reach_distance: np.ndarray, params: RewardParameters) -> np.ndarray:
    """(N, 2) bool: robot grasps if its pads squeeze with more than ``contact_force`` (:func:`squeeze_force`),
    the squeeze is at least ``squeeze_share`` of each pad's force, and its end-effector is within
    ``grasp_radius`` of its grasp point."""
    squeeze = squeeze_force(fingertip_force)
    largest_pad_force = np.linalg.norm(fingertip_force, axis=-1).max(axis=-1)
    return ((squeeze > params.contact_force) & (squeeze >= params.squeeze_share * largest_pad_force)
            & (reach_distance < params.grasp_radius))


def compute_rewards(
    reach_distance: np.ndarray,
    grasp: np.ndarray,
    goal_distance: np.ndarray,
    object_up_z: np.ndarray,
    params: RewardParameters,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-robot rewards (N, 2) and the terms (each (N, 2)) for logging.

    ``reach_distance`` (N, 2), ``grasp`` (N, 2) bool, ``goal_distance`` (N,), ``object_up_z`` (N,)
    the world-z component of the object's z axis.
    """
    team = np.all(grasp, axis=1, keepdims=True)
    tilt = np.arccos(np.clip(object_up_z, -1.0, 1.0))[:, None]
    terms = {
        "reach": 1.0 - np.tanh(reach_distance / params.reach_scale),
        "grasp": grasp.astype(float),
        "grasp_team": np.broadcast_to(team, grasp.shape).astype(float),
        "track": np.broadcast_to(1.0 - np.tanh(goal_distance[:, None] / params.track_scale), grasp.shape),
        "ori": np.broadcast_to(team * np.exp(-tilt / params.tilt_scale), grasp.shape),
    }
    reward = sum(REWARD_WEIGHTS[name] * value for name, value in terms.items())
    return reward, terms


class OutcomeTracker:
    """Per-environment episode history: was the object lifted, was it dropped afterwards."""

    def __init__(self, num_envs: int) -> None:
        self.lifted = np.zeros(num_envs, dtype=bool)
        self.dropped = np.zeros(num_envs, dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        self.lifted[mask] = False
        self.dropped[mask] = False

    def update(self, height_above_rest: np.ndarray, team_grasp: np.ndarray, lift_height: float) -> None:
        above = height_above_rest > lift_height
        self.dropped |= self.lifted & ~above & ~team_grasp
        self.lifted |= above

    def outcome(self, goal_distance: np.ndarray, success_radius: float) -> np.ndarray:
        """Outcome codes (N,) into :data:`OUTCOMES`, as of now."""
        code = np.full(goal_distance.shape, OUTCOME_CODE["transport"])
        code[~self.lifted] = OUTCOME_CODE["grasp_lift"]
        code[self.lifted & self.dropped] = OUTCOME_CODE["drop"]
        code[goal_distance < success_radius] = OUTCOME_CODE["success"]
        return code
