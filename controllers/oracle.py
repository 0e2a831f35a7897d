"""The object-aware model-based controller: the scripted plan told the episode's object.

``oracle`` is :mod:`controllers.scripted` given the privileged ground truth of each episode
(:class:`~hybrid_transport.env_api.ObjectKnowledge`: catalog entry, grasp points, centre of mass, mass,
friction) and using it the way a careful engineer would:

* **where to hold**: each robot goes for its own catalog grasp point instead of the blind plan's one
  offset (the cylinder is too short for it, the board too wide except at its handles);
* **how hard to squeeze**: the grip force the grasp needs (:func:`~hybrid_transport.grasp_feasibility.
  required_grip_force`, from the pad contacts' tilt, this robot's share of the weight and the friction)
  times ``grip_safety``, between ``min_grip`` and the HSR's full force;
* **how gently to lift**: where even the full force leaves less than ``gentle_margin`` times the need, it
  lifts and carries at ``gentle_speed`` instead of the plan's speed, since a faster lift adds inertial load.

Evaluation calls :meth:`OracleController.inform` at every episode start (``uses_object_knowledge``).
The blind controllers stay blind: this is the reference that says what knowing the object is worth.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from controllers.base import RobotController
from controllers.scripted import ScriptedController, ScriptedRobot
from controllers.transport_plan import PlanParameters
from hybrid_transport.env_api import ObjectKnowledge
from hybrid_transport.grasp_feasibility import GRAVITY, HSR_MAX_GRIP_FORCE, pad_contacts, required_grip_force, weight_shares


class OracleRobot(ScriptedRobot):
    """One robot of :class:`OracleController`: a scripted robot whose plan is set per episode."""

    def __init__(self, agent: int, *args, grip_safety: float, min_grip: float, gentle_margin: float,
                 gentle_speed: float, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.agent = agent
        self.base_plan = self.plan.params
        self.grip_safety, self.min_grip = grip_safety, min_grip
        self.gentle_margin, self.gentle_speed = gentle_margin, gentle_speed

    def plan_for(self, knowledge: ObjectKnowledge) -> PlanParameters:
        """This robot's plan for the object in ``knowledge`` (module docstring)."""
        spec = knowledge.spec
        contacts = pad_contacts(spec, spec.grasp_points[self.agent])
        load = knowledge.mass * GRAVITY * weight_shares(spec, float(knowledge.center_of_mass[0]))[self.agent]
        need = required_grip_force(load, knowledge.friction, (contacts[0].tilt, contacts[1].tilt))
        grip = float(np.clip(self.grip_safety * need / HSR_MAX_GRIP_FORCE, self.min_grip, 1.0))
        speed = self.base_plan.carry_speed
        if need * self.gentle_margin > HSR_MAX_GRIP_FORCE:
            speed = min(speed, self.gentle_speed)
        return dataclasses.replace(
            self.base_plan, grasp_offset=tuple(float(v) for v in knowledge.grasp_points_view[self.agent]),
            grip=grip, carry_speed=speed,
        )

    def inform(self, knowledge: ObjectKnowledge) -> None:
        self.plan.params = self.plan_for(knowledge)
        self.plan.reset()


class OracleController(ScriptedController):
    """Scripted whole-body IK that knows each episode's object (see the module docstring)."""

    name = "oracle"
    uses_object_knowledge = True

    def __init__(self, dt: float, plan: PlanParameters | None = None, *, grip_safety: float = 2.5,
                 min_grip: float = 0.6, gentle_margin: float = 1.5, gentle_speed: float = 0.07,
                 **robot_options) -> None:
        super().__init__(dt, plan, **robot_options)
        if not grip_safety >= 1.0:
            raise ValueError(f"grip_safety must be >= 1, got {grip_safety}")
        if not 0.0 <= min_grip <= 1.0:
            raise ValueError(f"min_grip must be in [0, 1], got {min_grip}")
        if not gentle_margin >= 1.0 or not gentle_speed > 0.0:
            raise ValueError(f"gentle_margin must be >= 1 and gentle_speed > 0, got {gentle_margin}, {gentle_speed}")
        self.oracle_options = dict(grip_safety=grip_safety, min_grip=min_grip, gentle_margin=gentle_margin,
                                   gentle_speed=gentle_speed)

    def make_robot_controller(self, agent: int) -> RobotController:
        return OracleRobot(agent, self.robot_model, self.dt, self.plan, **self.oracle_options, **self.robot_options)

    def inform(self, knowledge: Sequence[ObjectKnowledge], mask: np.ndarray | None = None) -> None:
        """Tell every robot of the environments in ``mask`` (default: all) its episode's object."""
        rows = range(len(self._robots)) if mask is None else np.flatnonzero(mask)
        for k in rows:
            for robot in self._robots[k]:
                robot.inform(knowledge[k])
