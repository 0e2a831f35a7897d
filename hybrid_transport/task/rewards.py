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
* ``r_ori = carried * exp(-theta / 0.2)``, ``theta = arccos(z_obj . z_world)``: the object stays
  level while it is carried, ``carried`` meaning a team grasp *and* the object at least ``lift_height``
  above its resting height. An earlier form paid it for any team grasp, so two robots squeezing an
  object that still lay on the table earned half the reward they would earn at the goal (18.8 against
  37.4 per step): a local optimum that needs no lift.

The weights and every parameter are scenario settings (``[rewards]``, :class:`RewardParameters`), the
paper's weights by default.

Episode outcomes (:class:`OutcomeTracker`, decided from the episode's history):

* *lifted*: the object stood more than ``lift_height`` above its rest height while both robots squeezed it
  (:func:`squeezing`, wherever they hold it: the outcome records what happened physically, the reward's
  grasp asks for the grasp point) for ``lift_steps`` consecutive control steps (tipping one end up with one
  robot is no lift);
* *dropped*: after the lift, the two robots' squeeze was lost for ``drop_steps`` consecutive steps, whenever
  that happens (a release at the goal, a fall, a slip in the last step: all the same);
* success: ``d_goal < success_radius`` at the end of the episode;
* ``grasp_lift`` failure: never lifted; ``drop`` failure: lifted, then dropped; ``transport`` failure:
  lifted, not dropped, but farther than ``success_radius`` from the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the paper's reward weights
REWARD_WEIGHTS = {"reach": 3.0, "grasp": 4.0, "grasp_team": 7.5, "track": 20.0, "ori": 3.0}
OUTCOMES = ("success", "grasp_lift", "drop", "transport")
OUTCOME_CODE = {name: code for code, name in enumerate(OUTCOMES)}


@dataclass(frozen=True)
class RewardParameters:
    """Weights and term parameters (module docstring); lengths in m, forces in N, angles in rad."""

    weights: tuple[tuple[str, float], ...] = tuple(REWARD_WEIGHTS.items())
    reach_scale: float = 0.1
    track_scale: float = 0.3
    tilt_scale: float = 0.2
    contact_force: float = 1.0
    squeeze_share: float = 0.5
    grasp_radius: float = 0.05
    lift_height: float = 0.05
    lift_steps: int = 3
    drop_steps: int = 2

    def __post_init__(self) -> None:
        names = [name for name, _ in self.weights]
        if sorted(names) != sorted(REWARD_WEIGHTS):
            raise ValueError(f"reward weights must name exactly {sorted(REWARD_WEIGHTS)}, got {names}")
        if self.lift_steps < 1 or self.drop_steps < 1:
            raise ValueError(f"lift_steps and drop_steps must be >= 1, got {self.lift_steps}, {self.drop_steps}")


#: index of the gripper's closing axis in the fingertip force (the pads' frame y: the left finger opens along +y)
SQUEEZE_AXIS = 1


def squeeze_force(fingertip_force: np.ndarray) -> np.ndarray:
    """(N, 2) newtons: how hard each robot's pads are pushed apart, ``min(F_left . y, -F_right . y)``.

    ``fingertip_force`` is (N, 2, 2, 3): env, robot, finger (left, right), axis; forces on the pads in the
    pads' frame (the hand's orientation).
    """
    return np.minimum(fingertip_force[..., 0, SQUEEZE_AXIS], -fingertip_force[..., 1, SQUEEZE_AXIS])


def squeezing(fingertip_force: np.ndarray, params: RewardParameters) -> np.ndarray:
    """(N, 2) bool: robot's pads squeeze something, wherever it holds it: more than ``contact_force``
    (:func:`squeeze_force`), and the squeeze at least ``squeeze_share`` of each pad's force."""
    squeeze = squeeze_force(fingertip_force)
    largest_pad_force = np.linalg.norm(fingertip_force, axis=-1).max(axis=-1)
    return (squeeze > params.contact_force) & (squeeze >= params.squeeze_share * largest_pad_force)


def grasping(fingertip_force: np.ndarray, reach_distance: np.ndarray, params: RewardParameters) -> np.ndarray:
    """(N, 2) bool: robot :func:`squeezing` with its end-effector within ``grasp_radius`` of its grasp point
    (the reward's grasp)."""
    return squeezing(fingertip_force, params) & (reach_distance < params.grasp_radius)


def compute_rewards(
    reach_distance: np.ndarray,
    grasp: np.ndarray,
    goal_distance: np.ndarray,
    object_up_z: np.ndarray,
    height_above_rest: np.ndarray,
    params: RewardParameters,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-robot rewards (N, 2) and the terms (each (N, 2)) for logging.

    ``reach_distance`` (N, 2), ``grasp`` (N, 2) bool, ``goal_distance`` (N,), ``object_up_z`` (N,)
    the world-z component of the object's z axis, ``height_above_rest`` (N,) of the object (m).
    """
    team = np.all(grasp, axis=1, keepdims=True)
    carried = team & (height_above_rest[:, None] > params.lift_height)
    tilt = np.arccos(np.clip(object_up_z, -1.0, 1.0))[:, None]
    agents = grasp.shape[1]  # the per-team terms, repeated for each robot
    terms = {
        "reach": 1.0 - np.tanh(reach_distance / params.reach_scale),
        "grasp": grasp.astype(float),
        "grasp_team": team.repeat(agents, axis=1).astype(float),
        "track": (1.0 - np.tanh(goal_distance[:, None] / params.track_scale)).repeat(agents, axis=1),
        "ori": (carried * np.exp(-tilt / params.tilt_scale)).repeat(agents, axis=1),
    }
    weights = dict(params.weights)
    reward = sum(weights[name] * value for name, value in terms.items())
    return reward, terms


class OutcomeTracker:
    """Per-environment episode history: was the object lifted, was it dropped afterwards (module docstring)."""

    def __init__(self, num_envs: int, params: RewardParameters | None = None) -> None:
        self.params = params if params is not None else RewardParameters()
        self.lifted = np.zeros(num_envs, dtype=bool)
        self.dropped = np.zeros(num_envs, dtype=bool)
        self._carried_steps = np.zeros(num_envs, dtype=np.int64)
        self._released_steps = np.zeros(num_envs, dtype=np.int64)

    def reset(self, mask: np.ndarray) -> None:
        for history in (self.lifted, self.dropped, self._carried_steps, self._released_steps):
            history[mask] = 0

    def update(self, height_above_rest: np.ndarray, team_hold: np.ndarray) -> None:
        """One control step: the object's height above its rest height (N,) and whether both robots squeeze (N,)."""
        carried = team_hold & (height_above_rest > self.params.lift_height)
        self._carried_steps = np.where(carried, self._carried_steps + 1, 0)
        self._released_steps = np.where(team_hold, 0, self._released_steps + 1)
        self.dropped |= self.lifted & (self._released_steps >= self.params.drop_steps)
        self.lifted |= self._carried_steps >= self.params.lift_steps

    def outcome(self, goal_distance: np.ndarray, success_radius: float) -> np.ndarray:
        """Outcome codes (N,) into :data:`OUTCOMES`, as of now."""
        code = np.full(goal_distance.shape, OUTCOME_CODE["transport"])
        code[~self.lifted] = OUTCOME_CODE["grasp_lift"]
        code[self.lifted & self.dropped] = OUTCOME_CODE["drop"]
        code[goal_distance < success_radius] = OUTCOME_CODE["success"]
        return code
