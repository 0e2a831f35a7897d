"""The object-aware model-based controller: the scripted plan told the episode's object.

``oracle`` is :mod:`controllers.scripted` given the privileged ground truth of each episode
(:class:`~hybrid_transport.task.env_api.ObjectKnowledge`: catalog entry, grasp points, centre of mass, mass,
friction) and using it the way a careful engineer would:

* **where to hold**: each robot goes for its own catalog grasp point instead of the blind plan's one
  offset (the cylinder is too short for it, the board too wide except at its handles);
* **how hard to squeeze**: the grip force the grasp needs (:func:`~hybrid_transport.sim.grasp_feasibility.
  required_grip_force`, from the pad contacts' tilt, this robot's share of the weight and the friction)
  times ``grip_safety``, between ``min_grip`` and the HSR's full force;
* **how gently to lift**: where even the full force leaves less than ``gentle_margin`` times the need, it
  lifts and carries at ``gentle_speed`` instead of the plan's speed, since a faster lift adds inertial load.

The plan is a pure function of a per-robot :class:`GraspDescription` (grasp point, load, friction, pad tilts:
everything of the object it reads); :func:`describe` computes it from the truth. The ``estimated`` controller
(:mod:`controllers.estimated`) drives the same :meth:`OracleRobot.plan_for` with an estimate of it instead.

Evaluation calls :meth:`OracleController.inform` at every episode start (``uses_object_knowledge``).
The blind controllers stay blind: this is the reference that says what knowing the object is worth.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from controllers.base import RobotController
from controllers.scripted import ScriptedController, ScriptedOptions, ScriptedRobot
from controllers.transport_plan import PlanParameters
from hybrid_transport.config.schema import bounded
from hybrid_transport.kinematics import RobotModel
from hybrid_transport.sim.grasp_feasibility import (
    GRAVITY,
    HSR_MAX_GRIP_FORCE,
    pad_contacts,
    required_grip_force,
    weight_shares,
)
from hybrid_transport.task.env_api import ObjectKnowledge


@dataclass(frozen=True)
class OracleOptions(ScriptedOptions):
    """Options of the ``oracle`` controller: the scripted ones and how it uses what it knows of the object."""

    #: the grip force is this many times the force the grasp needs
    grip_safety: float = field(default=2.5, metadata=bounded(1.0, math.inf))
    #: least gripper command (share of the HSR's full force)
    min_grip: float = field(default=0.6, metadata=bounded(0.0, 1.0))
    #: lift gently where the full force is less than this many times the need
    gentle_margin: float = field(default=1.5, metadata=bounded(1.0, math.inf))
    #: m/s: the gentle lift and carry speed
    gentle_speed: float = field(default=0.07, metadata=bounded(0.0, math.inf, lo_open=True))


@dataclass(frozen=True)
class GraspDescription:
    """What one robot's plan reads of the object (:meth:`OracleRobot.plan_for`), in that robot's own view.

    ``grasp_point`` (m) is its grasp point in the object frame as its observation turns it; ``load`` (N) the weight
    it carries, :math:`W_i = m g s_i` with :math:`s_i` the lever-rule share about the centre of mass
    (:func:`~hybrid_transport.sim.grasp_feasibility.weight_shares`); ``friction`` the pad-object coefficient
    :math:`\\mu`; ``tilts`` (rad) the -y and the +y pad contact's flank tilt at its grasp point
    (:func:`~hybrid_transport.sim.grasp_feasibility.pad_contacts`). As a vector (:data:`DESCRIPTION_NAMES`) it is
    what an estimator of the object regresses (:mod:`controllers.estimated`).
    """

    grasp_point: tuple[float, float, float]
    load: float
    friction: float
    tilts: tuple[float, float]

    def as_vector(self) -> np.ndarray:
        """The description as a (:data:`DESCRIPTION_DIM`,) vector in :data:`DESCRIPTION_NAMES`' order."""
        return np.array([*self.grasp_point, self.load, self.friction, *self.tilts], dtype=float)

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> GraspDescription:
        """The description a (:data:`DESCRIPTION_DIM`,) vector holds; ValueError for another shape."""
        v = np.asarray(vector, dtype=float)
        if v.shape != (DESCRIPTION_DIM,):
            raise ValueError(f"a grasp description vector is ({DESCRIPTION_DIM},) {DESCRIPTION_NAMES}, got {v.shape}")
        return cls(grasp_point=(float(v[0]), float(v[1]), float(v[2])), load=float(v[3]), friction=float(v[4]),
                   tilts=(float(v[5]), float(v[6])))


DESCRIPTION_NAMES = ("grasp_x", "grasp_y", "grasp_z", "load", "friction", "tilt_left", "tilt_right")
DESCRIPTION_DIM = len(DESCRIPTION_NAMES)


def describe(knowledge: ObjectKnowledge, agent: int) -> GraspDescription:
    """Robot ``agent``'s :class:`GraspDescription` of the object in ``knowledge`` (the truth the oracle uses)."""
    spec = knowledge.spec
    contacts = pad_contacts(spec, spec.grasp_points[agent])
    load = knowledge.mass * GRAVITY * weight_shares(spec, float(knowledge.center_of_mass[0]))[agent]
    return GraspDescription(
        grasp_point=tuple(float(v) for v in knowledge.grasp_points_view[agent]), load=float(load),
        friction=float(knowledge.friction), tilts=(contacts[0].tilt, contacts[1].tilt),
    )


class OracleRobot(ScriptedRobot):
    """One robot of :class:`OracleController`: a scripted robot whose plan is set per episode."""

    def __init__(self, agent: int, robot: RobotModel, dt: float, plan: PlanParameters, options: OracleOptions) -> None:
        super().__init__(robot, dt, plan, options)
        self.agent = agent
        self.base_plan = self.plan.params
        self.grip_safety, self.min_grip = options.grip_safety, options.min_grip
        self.gentle_margin, self.gentle_speed = options.gentle_margin, options.gentle_speed

    def plan_for(self, description: GraspDescription) -> PlanParameters:
        """This robot's plan for an object described by ``description`` (module docstring): the grasp point, the
        grip command :math:`\\mathrm{clip}(k F / F_{max}, g_{min}, 1)` with :math:`F` the least squeeze per pad that
        holds the load, :math:`F(\\tan(\\varphi-\\theta_l) + \\tan(\\varphi-\\theta_r)) = W`, :math:`\\varphi =
        \\arctan\\mu` (:func:`~hybrid_transport.sim.grasp_feasibility.required_grip_force`), and the gentle speed
        where :math:`F \\cdot` ``gentle_margin`` :math:`> F_{max}`. A pure function of ``description``."""
        need = required_grip_force(description.load, description.friction, description.tilts)
        grip = float(np.clip(self.grip_safety * need / HSR_MAX_GRIP_FORCE, self.min_grip, 1.0))
        speed = self.base_plan.carry_speed
        if need * self.gentle_margin > HSR_MAX_GRIP_FORCE:
            speed = min(speed, self.gentle_speed)
        return dataclasses.replace(self.base_plan, grasp_offset=description.grasp_point, grip=grip, carry_speed=speed)

    def inform(self, knowledge: ObjectKnowledge) -> None:
        self.plan.params = self.plan_for(describe(knowledge, self.agent))
        self.plan.reset()


class OracleController(ScriptedController):
    """Scripted whole-body IK that knows each episode's object (see the module docstring)."""

    name = "oracle"
    uses_object_knowledge = True
    Options = OracleOptions

    def __init__(self, dt: float, plan: PlanParameters | None = None, **options) -> None:
        super().__init__(dt, plan, **options)
        o = self.options
        if not o.grip_safety >= 1.0:
            raise ValueError(f"grip_safety must be >= 1, got {o.grip_safety}")
        if not 0.0 <= o.min_grip <= 1.0:
            raise ValueError(f"min_grip must be in [0, 1], got {o.min_grip}")
        if not o.gentle_margin >= 1.0 or not o.gentle_speed > 0.0:
            raise ValueError(
                f"gentle_margin must be >= 1 and gentle_speed > 0, got {o.gentle_margin}, {o.gentle_speed}"
            )

    def make_robot_controller(self, agent: int) -> RobotController:
        return OracleRobot(agent, self.robot_model, self.dt, self.plan, self.options)

    def inform(self, knowledge: Sequence[ObjectKnowledge], mask: np.ndarray | None = None) -> None:
        """Tell every robot of the environments in ``mask`` (default: all) its episode's object."""
        rows = range(len(self._robots)) if mask is None else np.flatnonzero(mask)
        for k in rows:
            for robot in self._robots[k]:
                robot.inform(knowledge[k])
