"""The safety filter's reference implementation, for the tests (``from reference_qp import reference_solve``).

:func:`reference_solve` is the filter's nominal QP for one robot (the module docstring of
:mod:`hybrid_transport.kinematics.safety_filter`), composed from the generic pieces of :mod:`.tasks` and
:mod:`.limits` with Pinocchio kinematics and the filter's configured solver, instead of the filter's own batched
assembly. Its answer is the filter's wherever the filter's status is ``OK``; the tests hold the batched filter to it.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from hybrid_transport.kinematics.limits import (
    UNBOUNDED,
    AccelerationLimit,
    CommandBoundsLimit,
    HalfSpaceLimit,
    JointPositionLimit,
    JointVelocityLimit,
    KeepOutLimit,
    Limit,
    PlanarSpeedLimit,
)
from hybrid_transport.kinematics.qp import DifferentialIK, IKResult, QPStatus
from hybrid_transport.kinematics.robot_model import ARM_JOINTS, BASE_JOINTS
from hybrid_transport.kinematics.safety_filter import COMMAND_DIM, SafetyFilter
from hybrid_transport.kinematics.tasks import ReferenceTrackingTask


class ReferenceQP:
    """The reference QPs of one safety filter: the box-constrained one (it orients the speed polygon) and the full
    one, built once from the filter's robot, configuration and limits."""

    def __init__(self, safety: SafetyFilter) -> None:
        self.safety = safety
        cfg, robot, command = safety.config, safety.robot, safety.command
        self.arm = [robot.joint_index(name) for name in ARM_JOINTS]
        deceleration = np.full(robot.nv, np.inf)
        for j, k in enumerate(command.command_of_joint):
            if k >= 0:
                deceleration[j] = safety.max_acceleration[k]
        v_lower, v_upper = robot.v_lower.copy(), robot.v_upper.copy()
        for name in BASE_JOINTS[:2]:  # the planar speed limit replaces the world-axis slide ranges
            v_lower[robot.joint_index(name)], v_upper[robot.joint_index(name)] = -np.inf, np.inf
        # The base's per-axis bound (implied by the speed circle) as a command bound.
        box_lower = np.array([-safety.base_speed, -safety.base_speed, -UNBOUNDED, -UNBOUNDED, -UNBOUNDED])
        self.speed = PlanarSpeedLimit(command, safety.base_speed, cfg.base_speed_sides)
        self.half_space: HalfSpaceLimit | None = None
        self.keep_out: KeepOutLimit | None = None
        box_limits: list[Limit] = [
            JointPositionLimit(
                robot,
                command,
                cfg.position_gain,
                cfg.position_margin,
                max_deceleration=deceleration,
                return_velocity=np.minimum(robot.v_upper, -robot.v_lower),
            ),
            JointVelocityLimit(robot, command, v_lower, v_upper),
            AccelerationLimit(command, safety.max_acceleration),
            CommandBoundsLimit(command, box_lower, -box_lower),
        ]
        limits = [*box_limits, self.speed]
        if safety.half_space is not None:
            hs = safety.half_space
            self.half_space = HalfSpaceLimit(
                robot, [(p.frame, p.offset) for p in safety.guard_points], hs.normal, hs.offset, hs.gain,
                hs.max_acceleration, hs.share, command,
            )
            limits.append(self.half_space)
        if safety.keep_out is not None:
            ko, kc = safety.keep_out, cfg.keep_out
            assert kc is not None
            self.keep_out = KeepOutLimit(
                robot, kc.frame, ko.distance, planar=kc.planar, gain=ko.gain, deceleration=ko.deceleration,
                share=ko.share,
            )
            limits.append(self.keep_out)

        def tracking() -> ReferenceTrackingTask:
            return ReferenceTrackingTask(
                robot, COMMAND_DIM, cfg.frame, twist_weight=cfg.twist_weight, joint_weight=cfg.joint_weight
            )

        dt, solver = safety.dt, cfg.solver
        self.box_ik = DifferentialIK(robot, command, [tracking()], box_limits, dt, solver=solver, damping=0.0)
        self.ik = DifferentialIK(robot, command, [tracking()], limits, dt, solver=solver, damping=0.0)

    def solve(
        self,
        q: np.ndarray,
        u_ref: np.ndarray,
        u_prev: np.ndarray | None = None,
        half_space_offset: float | None = None,
        keep_out_point: np.ndarray | None = None,
        position_targets: np.ndarray | None = None,
    ) -> IKResult:
        """The nominal QP for one robot (arguments as :meth:`SafetyFilter.filter`'s): the box-constrained QP
        first, whose optimum's direction orients the speed polygon, then the full QP."""
        safety = self.safety
        r = safety.scale_to_speed_limit(np.asarray(u_ref, dtype=float)[None])[0]
        q_arr = np.asarray(q, dtype=float)
        prev = None if u_prev is None else np.asarray(u_prev, dtype=float)
        q_limits = None
        if position_targets is not None and np.all(np.isfinite(position_targets)):
            q_limits = q_arr.copy()
            q_limits[self.arm] = position_targets
        self.box_ik.tasks[0].set_reference(r)
        box = self.box_ik.solve(q_arr, prev, q_limits)
        if box.status != QPStatus.SOLVED:
            return box
        self.ik.tasks[0].set_reference(r)
        self.speed.direction = math.atan2(box.u[1], box.u[0])
        if self.half_space is not None:
            default = safety.config.half_space.offset if safety.config.half_space is not None else 0.0
            self.half_space.offset = default if half_space_offset is None else float(half_space_offset)
        if self.keep_out is not None:
            self.keep_out.set_point(keep_out_point)
        return self.ik.solve(q_arr, prev, q_limits)


_REFERENCES: weakref.WeakKeyDictionary[SafetyFilter, ReferenceQP] = weakref.WeakKeyDictionary()


def reference_solve(
    safety: SafetyFilter,
    q: np.ndarray,
    u_ref: np.ndarray,
    u_prev: np.ndarray | None = None,
    half_space_offset: float | None = None,
    keep_out_point: np.ndarray | None = None,
    position_targets: np.ndarray | None = None,
) -> IKResult:
    """``safety``'s nominal QP for one robot (:meth:`ReferenceQP.solve`), its reference QPs built at the first
    call for that filter and reused after."""
    reference = _REFERENCES.get(safety)
    if reference is None:
        reference = _REFERENCES[safety] = ReferenceQP(safety)
    return reference.solve(q, u_ref, u_prev, half_space_offset, keep_out_point, position_targets)
