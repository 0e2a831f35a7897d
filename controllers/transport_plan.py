"""The grasp-and-carry plan both model-based controllers follow, from one robot's local view.

Phases (per robot, no communication):

1. ``approach``: end-effector to ``approach_height`` above the grasp point, gripper open;
2. ``descend``: down to the grasp point;
3. ``close``: squeeze for ``close_time``, then wait ``settle_time`` for the partner, who follows
   the same script from a symmetric start and so closes at about the same time; the hand holds the
   grasp point it descended to (not wherever it happens to be: on a profile that narrows upwards a
   hand that follows its own drift lets the pads ride up and off the object);
4. ``carry``: move the end-effector with the desired object velocity: first straight up by
   ``lift_height``, then towards the goal, at most ``carry_speed``. Both robots observe the same
   object and goal, so they command the same world-frame motion of their grasp points and the
   object moves as one rigid body;
5. ``hold`` once the object is within ``hold_tolerance`` of the goal.

The grasp point is the robot's own end of the object: ``grasp_offset`` in the object frame turned
to face the robot (see :mod:`hybrid_transport.task.observations`). A blind controller (``scripted``,
``mpc``) knows nothing of the object and uses one offset for every object, 0.16 m from the centre
along the long axis: the best single choice for the seen objects (its pads end 2.5 cm inside the
cylinder's end, room for tracking error), since the 0.40 m cylinder ends
at 0.20 m while the board can only be held by its handles, 0.31 to 0.39 m out, so no one offset
fits all three. The object-aware ``oracle`` (:mod:`controllers.oracle`) gets each episode's grasp
points, mass and friction.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.base import DecentralizedController, RobotController
from controllers.local_view import LocalView
from hybrid_transport.kinematics import RobotModel
from hybrid_transport.kinematics.robot_model import VELOCITY_SCALE

if TYPE_CHECKING:
    from hybrid_transport.config.scenario import Scenario

PHASES = ("approach", "descend", "close", "carry", "hold")
#: arm_flex angle both tracking layers pull towards (arm near horizontal: good reach and lift range, and the
#: base stays clear of the table)
WORKING_ARM_FLEX = -1.4


@dataclass(frozen=True)
class PlanStep:
    """This control step's end-effector position target (base frame) and gripper command.

    ``feedforward`` marks a target that is one period's desired displacement away (carry, hold):
    the tracking layer should reach it within the period rather than converge to it gradually.
    """

    target: np.ndarray
    grip: float
    feedforward: bool

@dataclass(frozen=True)
class PlanParameters:
    grasp_offset: tuple[float, float, float] = (-0.16, 0.0, 0.008)
    approach_height: float = 0.10
    approach_tolerance: float = 0.015
    descend_tolerance: float = 0.006
    descend_timeout: float = 3.0
    close_time: float = 0.6
    settle_time: float = 0.6
    lift_height: float = 0.08
    carry_speed: float = 0.12
    hold_tolerance: float = 0.01
    grip: float = 0.75
    open_grip: float = -0.5


class GraspAndCarryPlan:
    """Phase machine producing an end-effector position target and a gripper command each step."""

    def __init__(self, params: PlanParameters, dt: float) -> None:
        self.params = params
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self.phase = "approach"
        self._timer = 0.0
        self._lift_start_z = 0.0

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self._timer = 0.0

    @property
    def phase_time(self) -> float:
        """Seconds since the current phase began."""
        return self._timer

    def step(self, view: LocalView) -> PlanStep:
        """This control step's target and gripper command."""
        p = self.params
        self._timer += self.dt
        ee = view.ee.translation
        grasp = view.object_point(np.asarray(p.grasp_offset))
        above = grasp + np.array([0.0, 0.0, p.approach_height])

        if self.phase == "approach":
            if np.linalg.norm(ee - above) < p.approach_tolerance:
                self._enter("descend")
            else:
                return PlanStep(above, p.open_grip, feedforward=False)
        if self.phase == "descend":
            if np.linalg.norm(ee - grasp) < p.descend_tolerance or self._timer > p.descend_timeout:
                self._enter("close")
            else:
                return PlanStep(grasp, p.open_grip, feedforward=False)
        if self.phase == "close":
            if self._timer >= p.close_time + p.settle_time:
                self._enter("carry")
                self._lift_start_z = view.object_pos[2]
            else:
                # Hold the grasp point, as observed on the object, while squeezing: following the hand's own
                # drift would let the pads ride up a narrowing profile and off it.
                return PlanStep(grasp, p.grip, feedforward=False)
        goal = view.goal_vector
        if self.phase == "carry" and np.linalg.norm(goal) < p.hold_tolerance:
            self._enter("hold")
        if self.phase == "hold":
            return PlanStep(ee + goal, p.grip, feedforward=False)
        return PlanStep(ee + self._carry_step(view), p.grip, feedforward=True)

    def _carry_step(self, view: LocalView) -> np.ndarray:
        """Desired object displacement over one control period."""
        p = self.params
        max_step = p.carry_speed * self.dt
        goal = view.goal_vector
        lifted = view.object_pos[2] - self._lift_start_z
        if lifted < p.lift_height and goal[2] > 0:
            return np.array([0.0, 0.0, min(max_step, goal[2])])
        distance = np.linalg.norm(goal)
        return goal if distance <= max_step else goal * (max_step / distance)


class PlanFollowingController(DecentralizedController):
    """Base of the model-based controllers: every robot follows a :class:`GraspAndCarryPlan`.

    Holds the control period, the plan's parameters and the one Pinocchio model the robots share.
    """

    uses_previous_command = True

    def __init__(self, dt: float, plan: PlanParameters | None = None) -> None:
        super().__init__()
        self.dt = dt
        self.plan = plan if plan is not None else PlanParameters()
        self.robot_model = RobotModel()

    @classmethod
    def from_scenario(cls, scenario: Scenario, options: Any) -> PlanFollowingController:
        """The controller at the scenario's control period with validated ``options`` (the class's ``Options``)."""
        return cls(scenario.sim.control_period, **dataclasses.asdict(options))


class PlanFollowingRobot(RobotController):
    """Base of one robot's model-based controller: its plan, its failure count, reset at episode start.

    ``rate_limit_from_applied``: rate-limit from the command the environment applied (when it is
    handed over) rather than from the own previous action. Right where the controller's own QP
    models the limits the safety filter enforces (then the two differ by float32 rounding
    only). A controller that leaves the joint limits to the filter keeps its own previous
    action: fed the filter's clipped command, its unconstrained QP re-plans around a saturation
    it does not model; in ``scenarios/safety_filter_demo.toml`` both robots then back away from
    each other once lift and wrist saturate and drop the object (scripted and MPC 0 of 16 with
    the applied command, see the issue-10 notes in the README).
    """

    def __init__(
        self, robot: RobotModel, plan: PlanParameters, dt: float, rate_limit_from_applied: bool = True
    ) -> None:
        self.robot = robot
        self.rate_limit_from_applied = rate_limit_from_applied
        self.dt = dt
        self.plan = GraspAndCarryPlan(plan, dt)
        self.failures = 0  # tracking-layer solves that did not succeed (a zero command was sent)

    def reset(self) -> None:
        self.plan.reset()
        self.previous_command = None

    def command_before(self, view: LocalView) -> np.ndarray:
        """The previous command ``(5,)`` to rate-limit from: the one the environment applied when it
        was handed over (float64, what the safety filter measures acceleration from), else the
        previous action read back from the observation (float32)."""
        if self.previous_command is not None and self.rate_limit_from_applied:
            return self.previous_command
        return view.prev_action[:5] * VELOCITY_SCALE
