"""A model-based controller that adapts from its own sensing: the scripted plan with a probe-and-regrasp rule.

``adaptive`` is :mod:`controllers.scripted` (the same plan, the same whole-body IK) plus a decision rule on what
each robot observes of its own grasp, with no privileged information and no communication. It starts
``start_offset`` from the object's centre, 0.25 m, and corrects from evidence. It starts farther out than the blind
plan's 0.16 m because a correction inward is cheap and a grasp near the centre is not: at 0.16 m on the 0.6 to
0.65 m real-robot objects the bases come within the table's slow-down zone and the carry stalls (the scripted
controller's real-robot failures; this controller with 0.16 m: 0.78 and 0.82 on them in 100 trials, with 0.25 m:
16 of 16 each in a first look). One robot's state machine::

    approach -> descend -> close -> carry -> hold            (the scripted plan's phases)
                   |          |
                   |          +-- no squeeze felt during the close: the fingers closed on air, past the end
                   |              of the object -> reopen, slide the open hand inward by inward_step at the
                   |              grasp height
                   +-- the hand stalls above the grasp height: the pads landed on a top face, the section is
                       wider than the gripper opens there -> reopen, move the grasp point outward by
                       outward_step (towards a handle or a narrower end)
    carry: the object moves in the hand (slip) or tilts -> squeeze harder (grip + slip_grip_step, at most the
           full force) and carry at gentle_speed

After ``max_regrasps`` corrections the robot keeps the point it has. The evidence:

* *a squeeze*: the ternary force signal of the observation (:func:`hybrid_transport.task.observations.
  ternary_force`) rises across the pads, +1 on the left pad's closing axis or -1 on the right one's, at some step
  of the close: something between the pads pushed them apart. Closing on air gives no such event;
* *a stall*: during the descent the end-effector, more than ``landing_gap`` above its grasp point, comes down
  less than :data:`STALL_DESCENT` over a window of ``landing_time``;
* *a slip or tilt*: the object's position in the hand frame changes by more than ``slip_tolerance`` from where it
  was when the lift began, or its orientation by more than ``tilt_tolerance``.

Both robots of a symmetric object see the same evidence at about the same time and correct in step, so their
grasps stay paired; a robot never waits for its partner (neither can see the other's state).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.base import RobotController
from controllers.local_view import LocalView, local_view, squeeze_felt
from controllers.scripted import ScriptedController, ScriptedOptions, ScriptedRobot
from controllers.transport_plan import PlanParameters
from hybrid_transport.config.schema import bounded
from hybrid_transport.kinematics import RobotModel
from hybrid_transport.sim.quaternions import quat_conjugate, quat_multiply
from hybrid_transport.task.observations import OBS_SLICES

#: m: a descent slower than this per landing_time is a stall
STALL_DESCENT = 0.002


@dataclass(frozen=True)
class AdaptiveOptions(ScriptedOptions):
    """Options of the ``adaptive`` controller: the scripted ones and its decision rule (module doc)."""

    #: m: the first grasp point's distance from the object's centre along its long axis (the blind plan's: 0.16)
    start_offset: float = field(default=0.25, metadata=bounded(0.0, 1.0, lo_open=True))
    #: m: how far a regrasp after closing on air moves the grasp point towards the object's centre
    inward_step: float = field(default=0.06, metadata=bounded(0.0, 0.5, lo_open=True))
    #: m: how far a regrasp after landing on a top face moves it away from the centre
    outward_step: float = field(default=0.09, metadata=bounded(0.0, 0.5, lo_open=True))
    #: corrections of the grasp point per episode
    max_regrasps: int = field(default=4, metadata=bounded(0, 100))
    #: m: a hand this far above its grasp point that stops descending has landed on something
    landing_gap: float = field(default=0.012, metadata=bounded(0.0, 1.0, lo_open=True))
    #: s: how long the descent must stall to count as a landing
    landing_time: float = field(default=0.2, metadata=bounded(0.0, 10.0, lo_open=True))
    #: m: after an outward correction the hand comes back this high above the new grasp point (the plan's
    #: approach_height before the first), enough to clear the top face it landed on; after an inward one it
    #: slides in at the grasp height, its open fingers passing either side of the section it missed
    regrasp_height: float = field(default=0.05, metadata=bounded(0.0, 1.0, lo_open=True))
    #: m, rad: the object's motion in the hand since the lift began that counts as a slip or a tilt
    slip_tolerance: float = field(default=0.012, metadata=bounded(0.0, 1.0, lo_open=True))
    tilt_tolerance: float = field(default=0.15, metadata=bounded(0.0, math.pi, lo_open=True))
    #: share of the full grip force added at a slip
    slip_grip_step: float = field(default=0.15, metadata=bounded(0.0, 1.0))
    #: m/s: the carry speed after a slip
    gentle_speed: float = field(default=0.07, metadata=bounded(0.0, math.inf, lo_open=True))


class AdaptiveRobot(ScriptedRobot):
    """One robot of :class:`AdaptiveController` (module doc)."""

    def __init__(self, robot: RobotModel, dt: float, plan: PlanParameters, options: AdaptiveOptions) -> None:
        plan = dataclasses.replace(plan, grasp_offset=(-options.start_offset, *plan.grasp_offset[1:]))
        super().__init__(robot, dt, plan, options)
        self.options = options
        self.base_plan = plan
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.plan.params = self.base_plan
        self.regrasps = 0
        self.slips = 0
        self._squeezed = False
        self._stall_time = 0.0
        self._stall_z = math.inf
        self._hold_reference: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ the decision rule
    def regrasp(self, direction: float, step: float) -> None:
        """Reopen and go for a grasp point ``step`` further from (``direction = +1``) or nearer to (-1) the
        object's centre along its long axis."""
        params = self.plan.params
        x, y, z = params.grasp_offset
        # the offset's x is negative (the robot's own end of the object, module transport_plan): away from the
        # centre is more negative
        self.plan.params = dataclasses.replace(params, grasp_offset=(x + direction * step * math.copysign(1.0, x),
                                                                     y, z),
                                               approach_height=self.options.regrasp_height if direction > 0 else 0.0)
        self.regrasps += 1
        self._squeezed, self._hold_reference = False, None
        self._stall_time, self._stall_z = 0.0, math.inf
        self.plan.reset()

    def observe(self, obs: np.ndarray) -> None:
        """Update the rule's evidence from this step's observation and act on it (module doc)."""
        self._observe(local_view(self.robot, obs), obs)

    def _observe(self, view: LocalView, obs: np.ndarray) -> None:
        o = self.options
        plan = self.plan
        can_regrasp = self.regrasps < o.max_regrasps
        if plan.phase == "descend":
            ee_z = float(view.ee.translation[2])
            grasp_z = float(view.object_point(np.asarray(plan.params.grasp_offset))[2])
            # a stall: over a window of landing_time the hand came down less than STALL_DESCENT
            self._stall_time += self.dt
            if self._stall_time >= o.landing_time:
                stalled = self._stall_z - ee_z < STALL_DESCENT
                self._stall_z, self._stall_time = ee_z, 0.0
                if can_regrasp and stalled and ee_z - grasp_z > o.landing_gap:
                    self.regrasp(+1.0, o.outward_step)
        elif plan.phase == "close":
            self._squeezed |= squeeze_felt(obs)
            if can_regrasp and plan.phase_time >= plan.params.close_time and not self._squeezed:
                self.regrasp(-1.0, o.inward_step)
        elif plan.phase == "carry":
            pos = obs[OBS_SLICES["object_pos_in_ee"]].astype(float)
            quat = obs[OBS_SLICES["object_quat_in_ee"]].astype(float)
            if self._hold_reference is None:
                self._hold_reference = (pos, quat)
                return
            ref_pos, ref_quat = self._hold_reference
            turn = quat_multiply(quat_conjugate(ref_quat), quat)
            angle = 2.0 * math.acos(min(1.0, abs(float(turn[0]))))
            if np.linalg.norm(pos - ref_pos) > o.slip_tolerance or angle > o.tilt_tolerance:
                params = plan.params
                plan.params = dataclasses.replace(params, grip=min(1.0, params.grip + o.slip_grip_step),
                                                  carry_speed=min(params.carry_speed, o.gentle_speed))
                self.slips += 1
                self._hold_reference = (pos, quat)  # a new reference: the next slip is counted from here

    def act(self, obs: np.ndarray) -> np.ndarray:
        view = local_view(self.robot, obs)  # once per step: the rule and the plan read the same view
        self._observe(view, obs)
        return self.act_on(view)


class AdaptiveController(ScriptedController):
    """The scripted plan with the probe-and-regrasp rule, each robot on its own observation (module doc)."""

    name = "adaptive"
    Options = AdaptiveOptions

    def make_robot_controller(self, agent: int) -> RobotController:
        return AdaptiveRobot(self.robot_model, self.dt, self.plan, self.options)
