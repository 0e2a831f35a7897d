"""The command filter chain: the filters composed in a documented order, on selected action components.

Where this sits
---------------
::

  controller (policy | scripted | MPC) --> command filters --> safety-filter QP (Pinocchio whole-body IK) --> actuators

The filter chain shapes a controller's velocity references the way a real robot's command pipeline
(ROS nav2 ``velocity_smoother``, a network link, a motor driver's watchdog) would, so that a policy trained
in simulation meets the same delays, smoothing and limits it will meet on hardware. The safety-filter QP comes
*after* the chain: its joint-position, velocity and acceleration guarantees then hold on exactly the commands
that reach the actuators, whatever the filters did.

The chain filters the five velocity components of the 6-D action ``[base vx, base vy, arm_lift, arm_flex,
wrist_flex, gripper torque]`` (``components = [0, 1, 2, 3, 4]``); the gripper torque (index 5) bypasses it
unchanged by default. Everything here is plain numpy: arrays in, arrays out, usable outside the simulator.

Default order and why (nav2 ``velocity_smoother``)
--------------------------------------------------
``DEFAULT_ORDER = ("latency", "watchdog", "saturation", "lowpass", "accel", "deadband")``

* ``latency`` first: it models the transport from controller to robot; everything after it runs on the
  robot. A command that was not sent (``fresh`` False: an invalid action) or was dropped never arrives.
* ``watchdog`` right after it (the chain refuses any place but first or right after the latency): the robot
  watches for commands that stopped arriving, so a dropped command ages the held one and a run of drops longer
  than ``velocity_timeout`` stops the robot, in training as in deployment. Its stop (zero) then passes through
  the shaping filters, so a timeout decelerates within the acceleration limits, as nav2 does.
* ``saturation`` conditions the target before the dynamic filters (nav2 clamps the target before smoothing),
  which avoids windup: a rate limiter fed out-of-bounds targets would ramp its state beyond the bound, and a
  later saturation would hide that state as dead time when the command reverses.
* ``lowpass`` then ``accel``: the acceleration limit is applied after the smoothing, so it holds on the output
  (up to the deadband's snap to zero, which only ever stops). Both dynamic filters move from the previous
  output towards the (saturated) target without overshooting, so from the zero initial state the output never
  leaves ``[v_min, v_max]`` (tested on random commands).
* ``deadband`` last, on the output (nav2 applies ``deadband_velocity`` to the smoothed command): the low-pass
  and acceleration tails decay towards zero without ever reaching it, and a deadband before them would let
  those creep velocities through. The limiter's open-loop state is its own output before the deadband, so a
  ramp that starts below the deadband still grows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hybrid_transport.deploy.command_filters.base import CommandFilter, ShapedState
from hybrid_transport.deploy.command_filters.checks import BoolArray, FloatArray, positive_scalar
from hybrid_transport.deploy.command_filters.link import CommandLatency, CommandWatchdog
from hybrid_transport.deploy.command_filters.shaping import (
    AccelerationLimiter,
    Deadband,
    LowPassFilter,
    VelocitySaturation,
)

DEFAULT_ORDER: tuple[str, ...] = ("latency", "watchdog", "saturation", "lowpass", "accel", "deadband")
"""Filter order used when a config gives no ``order`` (see the module docstring for the reasoning)."""

DEFAULT_COMPONENTS: tuple[int, ...] = (0, 1, 2, 3, 4)
"""Action components the chain filters by default: base vx, vy and the three arm joint velocities.
Index 5 (gripper torque) bypasses the chain."""

_FILTER_KEYS: dict[str, tuple[str, ...]] = {
    "saturation": ("max_velocity", "min_velocity", "scale_velocities"),
    "accel": ("max_accel", "max_decel", "scale_velocities"),
    "lowpass": ("time_constant", "cutoff_hz"),
    "deadband": ("deadband",),
    "latency": ("delay", "jitter", "drop_probability", "seed"),
    "watchdog": ("velocity_timeout",),
}
_REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "saturation": ("max_velocity",),
    "accel": ("max_accel",),
    "lowpass": (),
    "deadband": ("deadband",),
    "latency": ("delay",),
    "watchdog": ("velocity_timeout",),
}
_TOP_KEYS = ("dt", "order", "components", "feedback", *_FILTER_KEYS)
FEEDBACK_MODES: tuple[str, ...] = ("open_loop", "closed_loop")
"""nav2's feedback modes: the acceleration limit relative to the limiter's own last output, or to the command
the robot applied (here: the safety filter's output, ``info["applied_command"]``)."""


def _build_filter(name: str, params: Mapping[str, Any], dt: float | None) -> CommandFilter:
    if name == "saturation":
        return VelocitySaturation(**params)
    if name == "deadband":
        return Deadband(**params)
    if dt is None:
        raise ValueError(f"filter {name!r} needs the control period 'dt' (seconds, > 0)")
    if name == "accel":
        return AccelerationLimiter(dt, **params)
    if name == "lowpass":
        return LowPassFilter(dt, **params)
    if name == "latency":
        return CommandLatency(dt, **params)
    return CommandWatchdog(dt, **params)


def _components(value: Any) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"'components' must be a non-empty list of action indices, got {value!r}")
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) and i >= 0 for i in value):
        raise ValueError(f"'components' must hold non-negative ints, got {value!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"'components' must not repeat an index, got {value!r}")
    return tuple(int(i) for i in value)


class CommandFilterChain(ShapedState):
    """An ordered list of command filters applied to selected components of the last axis.

    ``chain(command, fresh)`` takes commands shaped ``(*batch, W)`` (e.g. ``(N, 2, 6)`` actions), runs the
    filters in order on ``command[..., components]`` and returns a new array with those components replaced;
    the other components (by default the gripper torque, index 5) pass through unchanged. ``fresh`` (where
    the controller sent a command this step) goes to the latency, if the chain has one, else to the watchdog.
    A watchdog, if present, must be the first filter or come right after the latency, where it sees the
    latency's arrivals as fresh (see the module docstring). Per-dimension parameters have one value per entry
    of ``components``. ``feedback = "closed_loop"`` needs ``applied`` at every call (the command the robot
    applied at the previous step, zeros at the start, at least ``max(components) + 1`` wide); the
    acceleration limiter then starts from it. ``"open_loop"`` ignores ``applied``. ``watchdog_fired``
    (batch-shaped) is the watchdog's report of the last call. The state protocol (``reset(command_shape)``,
    ``reset()``, ``reset(mask=m)``) is :class:`ShapedState`'s: it allocates and resets every filter and
    ``watchdog_fired``.
    """

    _first_call = "the chain"

    def __init__(
        self,
        filters: Sequence[CommandFilter],
        components: Sequence[int] = DEFAULT_COMPONENTS,
        feedback: str = "open_loop",
    ) -> None:
        super().__init__()
        self.filters: tuple[CommandFilter, ...] = tuple(filters)
        self.components = _components(list(components))
        if feedback not in FEEDBACK_MODES:
            raise ValueError(f"'feedback' must be one of {', '.join(FEEDBACK_MODES)}, got {feedback!r}")
        self.feedback = feedback
        for position, command_filter in enumerate(self.filters):
            if not isinstance(command_filter, CommandFilter):
                raise ValueError(f"filters[{position}] is {command_filter!r}, not a CommandFilter")
            if isinstance(command_filter, CommandWatchdog) and position != 0 and not (
                position == 1 and isinstance(self.filters[0], CommandLatency)
            ):
                raise ValueError(
                    "the watchdog must be the first filter or come right after the latency: on stale steps the "
                    "command carries no new information and only the watchdog knows to ignore it"
                )
            command_filter.check_dimension(len(self.components))
        self.watchdog_fired: BoolArray = np.zeros(0, dtype=bool)
        self._index = np.array(self.components, dtype=np.intp)

    @property
    def order(self) -> tuple[str, ...]:
        """The filters' names, in the order they run."""
        return tuple(f.name for f in self.filters)

    def named(self, name: str) -> CommandFilter | None:
        """The chain's filter called ``name`` (one of the config sections, e.g. ``"latency"``), None if it has none."""
        return next((f for f in self.filters if f.name == name), None)

    @classmethod
    def from_config(cls, config: Mapping[str, Any], *, dt: float | None = None) -> CommandFilterChain:
        """Build and validate a chain from a plain dict (a TOML scenario section); see ``CONFIG_SCHEMA``.

        ``dt`` (the control period) comes from ``config["dt"]`` or this argument (they must agree when both
        are given). Everything is checked before a filter is built; errors name the offending key.
        """
        if not isinstance(config, Mapping):
            raise ValueError(f"command filter config must be a mapping, got {type(config).__name__}")
        unknown = [key for key in config if key not in _TOP_KEYS]
        if unknown:
            raise ValueError(f"unknown command filter config key {unknown[0]!r}; allowed keys: {', '.join(_TOP_KEYS)}")
        if "dt" in config:
            config_dt = positive_scalar(config["dt"], "'dt'")
            if dt is not None and not math.isclose(config_dt, dt, rel_tol=1e-12):
                raise ValueError(f"'dt' = {config_dt} in the config disagrees with the control period dt = {dt}")
            dt = config_dt
        elif dt is not None:
            dt = positive_scalar(dt, "dt")

        sections = [name for name in _FILTER_KEYS if name in config]
        if "order" in config:
            order = config["order"]
            if isinstance(order, (str, bytes)) or not isinstance(order, Sequence):
                raise ValueError(f"'order' must be a list of filter names ({', '.join(_FILTER_KEYS)}), got {order!r}")
            for name in order:
                if name not in _FILTER_KEYS:
                    raise ValueError(f"'order' names unknown filter {name!r}; allowed: {', '.join(_FILTER_KEYS)}")
                if name not in config:
                    raise ValueError(f"'order' lists {name!r} but the config has no {name!r} section")
            if len(set(order)) != len(order):
                raise ValueError(f"'order' lists a filter more than once: {list(order)!r}")
            unused = [name for name in sections if name not in order]
            if unused:
                raise ValueError(f"section {unused[0]!r} is configured but not listed in 'order' {list(order)!r}")
            names = tuple(order)
        else:
            names = tuple(name for name in DEFAULT_ORDER if name in config)

        components = _components(config.get("components", list(DEFAULT_COMPONENTS)))
        feedback = config.get("feedback", "open_loop")
        if feedback not in FEEDBACK_MODES:
            raise ValueError(f"'feedback' must be one of {', '.join(FEEDBACK_MODES)}, got {feedback!r}")
        filters: list[CommandFilter] = []
        for name in names:
            params = config[name]
            if not isinstance(params, Mapping):
                raise ValueError(f"section {name!r} must be a mapping of parameters, got {params!r}")
            allowed = _FILTER_KEYS[name]
            for key in params:
                if key not in allowed:
                    raise ValueError(f"unknown key '{name}.{key}'; allowed keys of {name!r}: {', '.join(allowed)}")
            for key in _REQUIRED_KEYS[name]:
                if key not in params:
                    raise ValueError(f"section {name!r} needs '{name}.{key}'")
            try:
                command_filter = _build_filter(name, params, dt)
                command_filter.check_dimension(len(components))
            except ValueError as err:
                raise ValueError(f"command filter section {name!r}: {err}") from err
            filters.append(command_filter)
        try:
            return cls(filters, components, feedback)
        except ValueError as err:
            raise ValueError(f"'order': {err}") from err

    def check_dimension(self, dim: int) -> None:
        """Raise ValueError if ``components`` index past commands ``dim`` wide."""
        if max(self.components) >= dim:
            raise ValueError(
                f"'components' {list(self.components)} index past the command width {dim}; "
                f"allowed indices: 0..{dim - 1}"
            )

    def _allocate(self, shape: tuple[int, ...]) -> None:
        filtered_shape = (*shape[:-1], len(self.components))
        for command_filter in self.filters:
            command_filter.reset(filtered_shape)
        self.watchdog_fired = np.zeros(shape[:-1], dtype=bool)

    def _reset_rows(self, rows: BoolArray) -> None:
        for command_filter in self.filters:
            command_filter.reset(mask=rows)
        self.watchdog_fired[rows] = False

    def __call__(
        self, command: ArrayLike, fresh: ArrayLike | None = None, applied: ArrayLike | None = None
    ) -> FloatArray:
        """Filter one step of commands; see the class docstring for ``fresh`` and ``applied``."""
        x = np.asarray(command, dtype=np.float64)
        if x.ndim == 0:
            raise ValueError("command must have at least one dimension (the action components)")
        if self._shape is None:
            self.reset(x.shape)
        elif x.shape != self._shape:
            raise ValueError(f"the chain was reset for commands of shape {self._shape}, got {x.shape}")
        if not np.isfinite(x).all():
            count = int(np.size(x) - np.count_nonzero(np.isfinite(x)))
            raise ValueError(f"command has {count} non-finite entries; sanitise commands before the filters")
        if self.feedback == "closed_loop":
            if applied is None:
                raise ValueError(
                    "closed-loop feedback needs applied=, the command the robot applied at the previous step "
                    "(zeros at the start)"
                )
            feedback = np.asarray(applied, dtype=np.float64)
            if feedback.shape[:-1] != x.shape[:-1] or feedback.shape[-1] <= max(self.components):
                raise ValueError(
                    f"applied has shape {feedback.shape}; closed-loop feedback needs the batch shape {x.shape[:-1]} "
                    f"and at least {max(self.components) + 1} components"
                )
            for command_filter in self.filters:
                if isinstance(command_filter, AccelerationLimiter):
                    command_filter.set_previous(feedback[..., self._index])
        output = x.copy()
        y = x[..., self._index]
        arrived = fresh
        for command_filter in self.filters:
            if isinstance(command_filter, CommandLatency):
                # behind a controller-side watchdog every step carries a command (the watchdog's output)
                y = command_filter(y, None if self.filters[0] is not command_filter else fresh)
                arrived = command_filter.arrived
            elif isinstance(command_filter, CommandWatchdog):
                y = command_filter(y, arrived)
                self.watchdog_fired = command_filter.fired.copy()
            else:
                y = command_filter(y)
        output[..., self._index] = y
        return output


CONFIG_SCHEMA: dict[str, str] = {
    "dt": "float > 0, control period in seconds; required if accel, lowpass or watchdog is configured "
    "(or pass dt= to from_config)",
    "order": f"list of filter names, each with its section, each at most once, watchdog first; "
    f"default: the configured sections in {list(DEFAULT_ORDER)}",
    "components": f"list of distinct action indices >= 0 to filter; default {list(DEFAULT_COMPONENTS)}",
    "feedback": f"one of {list(FEEDBACK_MODES)}; default 'open_loop'",
    "saturation.max_velocity": "float or list, >= 0 (inf allowed); required",
    "saturation.min_velocity": "float or list, <= 0 (-inf allowed); default -max_velocity",
    "saturation.scale_velocities": "bool or list of lists of component positions; default false",
    "accel.max_accel": "float or list, finite > 0 (units/s^2); required",
    "accel.max_decel": "float or list, finite > 0 (a magnitude); default max_accel",
    "accel.scale_velocities": "bool or list of lists of component positions; default false",
    "lowpass.time_constant": "float or list, finite > 0 (s); exactly one of time_constant / cutoff_hz",
    "lowpass.cutoff_hz": "float or list, finite > 0 (Hz); tau = 1 / (2 pi cutoff_hz)",
    "deadband.deadband": "float or list, finite >= 0; required",
    "latency.delay": "float, finite >= 0 (s); required",
    "latency.jitter": "float, finite >= 0 (s, uniform extra delay in [0, jitter)); default 0",
    "latency.drop_probability": "float in [0, 1); default 0",
    "latency.seed": "int >= 0, seeds the jitter and drop draws; default 0",
    "watchdog.velocity_timeout": "float, finite >= 0 (s); required",
}
"""The config keys ``CommandFilterChain.from_config`` accepts, with types, ranges and defaults."""
