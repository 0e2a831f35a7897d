"""The oracle's plan driven by an estimate of the object from each robot's own observation history.

``estimated`` is :mod:`controllers.oracle` with the truth replaced by an estimate: every robot plans with
:meth:`~controllers.oracle.OracleRobot.plan_for` (grasp point, grip command from the load, friction and pad tilts,
gentle carry speed) applied to a :class:`~controllers.oracle.GraspDescription` that a :class:`DescriptionEstimator`
computes from that robot's own observations. Nothing privileged is read at run time and the robots do not
communicate: the estimator's row of robot ``a`` of environment ``k`` reads only that robot's observation history.
The estimator is injected (this package never imports ``learning``); the learned one, a recurrent regressor
trained on this controller's own rollouts, is :mod:`learning.estimator`.

One robot, per episode::

    first step: plan = plan_for(prior estimate)               (before contact the estimate is the prior)
    approach:   follow the plan; the estimate is updated but not used (no contact yet, nothing to learn from)
    descend, close (contact):
        d = plan_for(estimate)
        if the close has run its close_time with no squeeze felt (the fingers closed on air: the adaptive
        controller's evidence, controllers.local_view.squeeze_felt), regrasps < max_regrasps:
            remember the point as a failed close; go for d.grasp moved along the object to at least air_step
            from the point (towards the estimate)
        elif |d.grasp - plan.grasp| > replan_distance for confirm_time in a row, regrasps < max_regrasps, and
           the grasp is not holding (descending, or closing with both fingers closed):
            remember a close's point as a failed close; go for d.grasp
        a regrasp's point never lies within air_step of a failed close (then air_step inside the innermost)
        a regrasp goes inward (nearer the centre) sliding in at the grasp height, its open fingers passing either
        side of the section, outward from regrasp_height above it (clearing a top face); the plan restarts at its
        approach phase
        grip  <- max(grip, d.grip)                             (never relaxes once planned)
        speed <- min(speed, d.carry_speed)
    carry, hold: grip and speed as above; the grasp point stays (the object is in the hand)

With a perfect estimator (the truth from the first step on) no estimate ever moves, no regrasp happens and every
plan equals the oracle's: the episodes are the oracle's, bit for bit (tests/test_estimated_controller.py). Why a
threshold: a learned estimate is a conditional mean that keeps moving by small amounts as evidence comes in; a
regrasp costs seconds of a 12 s episode, so only a move larger than the pads' reach along the object
(``replan_distance``, default 4 cm, more than the pad length and the tracking error) is worth one, and only once it
has lasted ``confirm_time`` (the estimate swings while the hand moves onto the object and the pads settle; acting on
a swing sends the hand away from a grasp that was about to hold). Why an air close moves the hand whatever the
estimate: it is hard evidence that nothing is there, while the estimate, a conditional mean, stops short of an
object far from the prior (on the 0.28 m thick bar it settled 1 to 3 cm from where the fingers had just closed on
air, inside the replan distance, and was pulled back out towards the prior after a second air close: 9 of 16
episodes failed so, `probe-grasp`); the step follows the estimate's direction rather than always inwards, since a
frame's hole is air with the object outwards. Why only while the grasp is not holding: once
the fingers have stopped on something, the pads hold the object there, and a grasp that holds is what the plan
needs, whether or not it is the catalog's point; the estimate, a conditional mean over every object the histories
fit, keeps pulling towards the average of those (in the training rollouts before this gate, the cylinder regrasped
correctly inward, closed on it, and was then sent back out on the estimate alone). The finger opening is the
robot's own joint reading, the one observation that the deployment's sensor models leave exact. Why the grip only
rises: an estimate that falls
during the lift (a lighter-looking object) must not loosen a grasp that holds.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from controllers.base import RobotController
from controllers.local_view import local_view, squeeze_felt
from controllers.oracle import (
    DESCRIPTION_DIM,
    GraspDescription,
    OracleController,
    OracleOptions,
    OracleRobot,
)
from controllers.transport_plan import PlanParameters
from hybrid_transport.config.schema import bounded
from hybrid_transport.kinematics import RobotModel
from hybrid_transport.task.env import NUM_AGENTS


class DescriptionEstimator(Protocol):
    """Per-robot estimates of the :class:`~controllers.oracle.GraspDescription`, one row per robot, batched.

    ``reset`` starts episodes (all, or those of ``mask``); ``prior(num_envs)`` is the estimate before any contact
    (N, 2, :data:`~controllers.oracle.DESCRIPTION_DIM`); ``update(obs)`` takes the step's observations (N, 2, 27)
    and returns the estimates after them (same shape). Row (k, a) may depend only on robot a of environment k's
    observations since its episode began.
    """

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None: ...

    def prior(self, num_envs: int) -> np.ndarray: ...

    def update(self, obs: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class EstimatedOptions(OracleOptions):
    """Options of the ``estimated`` controller: the oracle's and when to act on a changed estimate (module doc)."""

    #: m: a regrasp when the estimated grasp point lies farther than this from the planned one during contact
    replan_distance: float = field(default=0.04, metadata=bounded(0.0, 1.0, lo_open=True))
    #: s: how long the estimate must stay farther than replan_distance before the robot regrasps
    confirm_time: float = field(default=0.3, metadata=bounded(0.0, 10.0))
    #: regrasps per episode
    max_regrasps: int = field(default=3, metadata=bounded(0, 100))
    #: m: an outward regrasp comes back this high above the new grasp point (the plan's approach_height first)
    regrasp_height: float = field(default=0.05, metadata=bounded(0.0, 1.0, lo_open=True))
    #: m: after the fingers close on air the grasp point moves at least this far along the object (towards the
    #: estimate), and no regrasp goes back within this distance of a point where a close held nothing
    air_step: float = field(default=0.04, metadata=bounded(0.0, 0.5, lo_open=True))


class EstimatedRobot(OracleRobot):
    """One robot of :class:`EstimatedController`: the oracle's plan on an estimate (module doc)."""

    def __init__(self, agent: int, robot: RobotModel, dt: float, plan: PlanParameters,
                 options: EstimatedOptions) -> None:
        super().__init__(agent, robot, dt, plan, options)
        self.options = options
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.plan.params = self.base_plan
        self.regrasps = 0
        self._away_time = 0.0  # how long the estimated grasp point has been farther than replan_distance
        self._squeezed = False  # whether the pads have felt the object during this close
        self.failed_reaches: list[float] = []  # |x| of the grasp points where a close held nothing
        self._prior: GraspDescription | None = None

    def start(self, prior: GraspDescription) -> None:
        """Plan the episode from the estimate before contact (called before the episode's first step)."""
        self._prior = prior
        self.plan.params = self.plan_for(prior)

    def regrasp(self, params: PlanParameters) -> None:
        """Reopen and go for ``params``' grasp point: inward at the grasp height, outward from regrasp_height."""
        old_x, new_x = self.plan.params.grasp_offset[0], params.grasp_offset[0]
        # the offset's x is negative (the robot's own end of the object): outward is more negative
        outward = abs(new_x) > abs(old_x)
        self.plan.params = dataclasses.replace(params,
                                               approach_height=self.options.regrasp_height if outward else 0.0)
        self.regrasps += 1
        self._away_time, self._squeezed = 0.0, False
        self.plan.reset()

    def clear_of_failed_closes(self, reach: float) -> float:
        """``reach`` (distance from the object's centre along its axis), unless it lies within ``air_step`` of a
        point where a close held nothing (:attr:`failed_reaches`): then ``air_step`` inside the innermost of them."""
        step = self.options.air_step
        if any(abs(reach - failed) < step - 1e-9 for failed in self.failed_reaches):  # a step exactly will do
            reach = min(self.failed_reaches) - step
        return max(reach, step)

    def air_regrasp_reach(self, current: float, estimate: float) -> float:
        """Where to hold next after the fingers closed on air at ``current`` (already in :attr:`failed_reaches`),
        the estimate saying ``estimate`` (module doc): the estimate, moved to ``current +- air_step`` (towards it;
        inwards if equal) if nearer than that, and clear of the failed closes."""
        step = self.options.air_step
        reach = estimate
        if abs(reach - current) < step:
            reach = current + step if estimate > current else current - step
        return self.clear_of_failed_closes(reach)

    def act_estimated(self, obs: np.ndarray, estimate: GraspDescription) -> np.ndarray:
        """The action for this step's observation, acting on ``estimate`` as the module doc says."""
        if self._prior is None:
            raise RuntimeError("EstimatedRobot.start(prior) must be called before the episode's first step")
        plan = self.plan
        view = local_view(self.robot, obs)
        if plan.phase != "approach":
            wanted, current = self.plan_for(estimate), plan.params
            grip, speed = max(wanted.grip, current.grip), min(wanted.carry_speed, current.carry_speed)
            failing = plan.phase == "descend" or (plan.phase == "close" and bool(view.fingers_closed.all()))
            away = failing and math.dist(wanted.grasp_offset, current.grasp_offset) > self.options.replan_distance
            self._away_time = self._away_time + self.dt if away else 0.0
            if plan.phase == "close":
                self._squeezed |= squeeze_felt(obs)
            on_air = plan.phase == "close" and plan.phase_time >= current.close_time and not self._squeezed
            can_regrasp = self.regrasps < self.options.max_regrasps
            here, there = abs(float(current.grasp_offset[0])), abs(float(wanted.grasp_offset[0]))
            reach = None
            if on_air and can_regrasp:
                self.failed_reaches.append(here)
                reach = self.air_regrasp_reach(here, there)
            elif away and self._away_time >= self.options.confirm_time and can_regrasp:
                if plan.phase == "close":  # the fingers closed with nothing between them: a failed close
                    self.failed_reaches.append(here)
                reach = self.clear_of_failed_closes(there)
            if reach is not None:
                point = (math.copysign(reach, current.grasp_offset[0]), *wanted.grasp_offset[1:])
                self.regrasp(dataclasses.replace(wanted, grasp_offset=point, grip=grip, carry_speed=speed))
            elif (grip, speed) != (current.grip, current.carry_speed):
                plan.params = dataclasses.replace(current, grip=grip, carry_speed=speed)
        return self.act_on(view)


class EstimatedController(OracleController):
    """The oracle's plan on a :class:`DescriptionEstimator`'s estimates, each robot on its own history."""

    name = "estimated"
    uses_object_knowledge = False
    Options = EstimatedOptions

    def __init__(self, dt: float, estimator: DescriptionEstimator, plan: PlanParameters | None = None,
                 **options) -> None:
        super().__init__(dt, plan, **options)
        self.estimator = estimator
        self._starting = np.zeros(0, dtype=bool)

    def make_robot_controller(self, agent: int) -> RobotController:
        return EstimatedRobot(agent, self.robot_model, self.dt, self.plan, self.options)

    def inform(self, knowledge: Sequence, mask: np.ndarray | None = None) -> None:
        raise TypeError("the estimated controller is not told the object: it estimates it")

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        super().reset(num_envs, mask)
        self.estimator.reset(num_envs, mask)
        if len(self._starting) != num_envs:
            self._starting = np.ones(num_envs, dtype=bool)
        self._starting[slice(None) if mask is None else np.asarray(mask, dtype=bool)] = True

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        n = len(self._robots)
        if obs.ndim != 3 or obs.shape[:2] != (n, NUM_AGENTS):
            raise ValueError(f"observations must be (num_envs={n}, 2, 27), got {obs.shape}")
        if self._starting.any():
            prior = self._checked(self.estimator.prior(n), "prior")
            for k in np.flatnonzero(self._starting):
                for a, robot in enumerate(self._robots[k]):
                    robot.start(GraspDescription.from_vector(prior[k, a]))
            self._starting[:] = False
        estimates = self._checked(self.estimator.update(obs), "update")
        actions = np.stack([
            np.stack([robot.act_estimated(obs[k, a], GraspDescription.from_vector(estimates[k, a]))
                      for a, robot in enumerate(robots)])
            for k, robots in enumerate(self._robots)
        ])
        return np.clip(actions, -1.0, 1.0)

    def _checked(self, estimates: np.ndarray, what: str) -> np.ndarray:
        estimates = np.asarray(estimates, dtype=float)
        shape = (len(self._robots), NUM_AGENTS, DESCRIPTION_DIM)
        if estimates.shape != shape:
            raise ValueError(f"the estimator's {what} must be {shape} (num_envs, robots, description), "
                             f"got {estimates.shape}")
        return estimates
