"""Sim-to-real command filters: the real robot's command pipeline, applied to batched velocity commands.

Between the controller and the safety-filter QP, :class:`CommandFilterChain` runs, by default
(``DEFAULT_ORDER``, after nav2's ``velocity_smoother``): the link (:mod:`.link`: ``latency``, then the robot's
``watchdog``), then the shaping filters (:mod:`.shaping`: ``saturation``, ``lowpass``, ``accel``, ``deadband``).
:mod:`.chain` documents where the chain sits and why this order; :mod:`.base` the shape-and-mask state protocol
and per-row parameters; :mod:`.checks` holds the validation helpers.
"""

from hybrid_transport.deploy.command_filters.base import CommandFilter, ShapedState
from hybrid_transport.deploy.command_filters.chain import (
    CONFIG_SCHEMA,
    DEFAULT_COMPONENTS,
    DEFAULT_ORDER,
    FEEDBACK_MODES,
    CommandFilterChain,
)
from hybrid_transport.deploy.command_filters.checks import BoolArray, FloatArray
from hybrid_transport.deploy.command_filters.link import CommandLatency, CommandWatchdog
from hybrid_transport.deploy.command_filters.shaping import (
    AccelerationLimiter,
    Deadband,
    LowPassFilter,
    VelocitySaturation,
)

__all__ = [
    "CONFIG_SCHEMA",
    "DEFAULT_COMPONENTS",
    "DEFAULT_ORDER",
    "FEEDBACK_MODES",
    "AccelerationLimiter",
    "BoolArray",
    "CommandFilter",
    "CommandFilterChain",
    "CommandLatency",
    "CommandWatchdog",
    "Deadband",
    "FloatArray",
    "LowPassFilter",
    "ShapedState",
    "VelocitySaturation",
]
