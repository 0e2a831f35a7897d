"""The kinematic layer: Pinocchio robot model, differential-IK QP (tasks, limits, solvers), safety filter.

``qdot = S(q) u``: every QP here optimizes a command ``u`` of a command space
(:mod:`.command_space`); tasks (:mod:`.tasks`) add cost terms, limits (:mod:`.limits`) add
bounds and inequality rows, :mod:`.qp` assembles and solves them by solver name, and
:mod:`.safety_filter` is the QP that sits between controllers and actuators.
"""

from hybrid_transport.kinematics.batch_kinematics import BatchKinematics, BodyPoint
from hybrid_transport.kinematics.command_space import BaseFrameCommand, CommandSpace, JointVelocityCommand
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
    braking_speed,
    braking_velocity_bounds,
    point_jacobian,
)
from hybrid_transport.kinematics.osqp_workspace import OSQPWorkspace
from hybrid_transport.kinematics.qp import (
    DEFAULT_SOLVER,
    SOLVERS,
    DaqpDirect,
    DifferentialIK,
    IKResult,
    QPStatus,
    QuadraticProgram,
    make_solver,
    solve_or_none,
)
from hybrid_transport.kinematics.robot_model import (
    BASE_FRAME,
    EE_FRAME,
    LEFT_FINGERTIP_FRAME,
    RIGHT_FINGERTIP_FRAME,
    RobotModel,
)
from hybrid_transport.kinematics.safety_filter import (
    TOLERANCE,
    BatchFilterResult,
    FilterCounters,
    FilterResult,
    FilterStatus,
    HalfSpaceConfig,
    KeepOutConfig,
    SafetyFilter,
    SafetyFilterConfig,
    guard_points,
    solve_box_qp,
)
from hybrid_transport.kinematics.state import KinematicState
from hybrid_transport.kinematics.tasks import (
    BasePoseTask,
    FramePoseTask,
    FramePositionTask,
    PostureTask,
    ReferenceTrackingTask,
    Task,
)

__all__ = [
    "BASE_FRAME",
    "DEFAULT_SOLVER",
    "EE_FRAME",
    "LEFT_FINGERTIP_FRAME",
    "RIGHT_FINGERTIP_FRAME",
    "SOLVERS",
    "UNBOUNDED",
    "AccelerationLimit",
    "BaseFrameCommand",
    "BatchKinematics",
    "BodyPoint",
    "BasePoseTask",
    "BatchFilterResult",
    "CommandBoundsLimit",
    "CommandSpace",
    "DaqpDirect",
    "DifferentialIK",
    "FilterCounters",
    "FilterResult",
    "FilterStatus",
    "HalfSpaceLimit",
    "FramePoseTask",
    "FramePositionTask",
    "HalfSpaceConfig",
    "IKResult",
    "JointPositionLimit",
    "JointVelocityCommand",
    "JointVelocityLimit",
    "KeepOutConfig",
    "KeepOutLimit",
    "KinematicState",
    "Limit",
    "OSQPWorkspace",
    "PlanarSpeedLimit",
    "PostureTask",
    "QPStatus",
    "QuadraticProgram",
    "ReferenceTrackingTask",
    "RobotModel",
    "SafetyFilter",
    "SafetyFilterConfig",
    "TOLERANCE",
    "Task",
    "braking_speed",
    "braking_velocity_bounds",
    "guard_points",
    "make_solver",
    "point_jacobian",
    "solve_box_qp",
    "solve_or_none",
]
