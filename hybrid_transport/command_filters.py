"""Sim-to-real command filters: the real robot's command pipeline, applied to batched velocity commands.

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

Shapes and state
----------------
Every filter works on commands shaped ``(*batch, D)``, e.g. ``(N, 2, 5)`` for N environments x 2 robots x
5 velocity components. Per-dimension parameters are scalars or length-D vectors (broadcast over the batch).
State is allocated by ``reset(command_shape)`` (or on the first call, from the command's shape) and updated
in place; nothing loops over environments in Python. ``reset(mask=m)`` resets only the rows where the boolean
``m`` is True; ``m`` has the batch shape or a leading part of it (``(N,)`` resets whole environments of an
``(N, 2, D)`` batch), the way episode boundaries arrive in a batched environment. Non-finite commands are
refused with a ``ValueError`` (a NaN would poison the low-pass and acceleration state for good): bringing a
NaN-emitting controller to a safe stop is the caller's job, before the chain.

The filters (``dt`` is the control period)
-------------------------------------------
``saturation``  ``y = clip(x, v_min, v_max)``, ``v_min <= 0 <= v_max`` (nav2 ``min_velocity``/``max_velocity``).
``accel``       rate limit relative to the previous output ``y_{k-1}`` (nav2 ``max_accel``/``max_decel``, both
                given as positive magnitudes here): ``|v|`` may grow by at most ``a dt`` per step and shrink by
                at most ``d dt``; a step that crosses zero spends ``|y_{k-1}| / d`` seconds decelerating and the
                rest of ``dt`` accelerating the other way.
``lowpass``     ``y_k = y_{k-1} + alpha (x_k - y_{k-1})``, ``alpha = 1 - exp(-dt / tau)``: the exact
                zero-order-hold discretisation of ``tau y' + y = x``, so a unit step gives
                ``y_k = 1 - exp(-k dt / tau)``. ``tau`` is ``time_constant`` or ``1 / (2 pi cutoff_hz)``.
``deadband``    ``y = 0`` where ``|x| < deadband``, else ``x`` (nav2 ``deadband_velocity``).
``latency``     ``y_t = x_{t-k}`` for a fixed ``k = latency_steps``; zeros for ``t < k``.
``watchdog``    holds the last fresh command while its age is at most ``velocity_timeout`` seconds, then
                outputs zero (nav2 ``velocity_timeout``); the call takes a boolean ``fresh`` mask saying where a
                new command arrived this step.

Default order and why
---------------------
``DEFAULT_ORDER = ("watchdog", "latency", "deadband", "saturation", "lowpass", "accel")``

* ``watchdog`` first, and the chain refuses any other place for it: on a step where ``fresh`` is False the
  command array carries no new information, and the watchdog is the only filter that knows to ignore it; a
  stateful filter before it would ingest the stale values. Putting it before ``latency`` loses nothing: a fixed
  delay commutes with the watchdog when the ``fresh`` flags are delayed alongside, so watchdog-then-latency equals
  a robot-side watchdog behind the network delay (tested). Its stop (zero) then passes through the shaping
  filters, so a timeout decelerates within the acceleration limits, as nav2 does.
* ``latency`` next: it models the transport from controller to robot; what the robot's own pipeline does
  happens after arrival.
* ``deadband`` and ``saturation`` condition the target before the dynamic filters (nav2 also clamps the
  target before smoothing). Saturating *before* ``lowpass``/``accel`` avoids windup: a rate limiter fed
  out-of-bounds targets would ramp its internal state beyond the bound, and a later saturation would hide
  that state as dead time when the command reverses.
* ``lowpass`` then ``accel``: the acceleration limit is applied last, so it holds exactly on the output.
  The output still respects the velocity bounds: both dynamic filters move from the previous output towards the
  (saturated) target without overshooting, so from the zero initial state (``v_min <= 0 <= v_max``) the output
  never leaves ``[v_min, v_max]`` (tested on random commands).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

DEFAULT_ORDER: tuple[str, ...] = ("watchdog", "latency", "deadband", "saturation", "lowpass", "accel")
"""Filter order used when a config gives no ``order`` (see the module docstring for the reasoning)."""

DEFAULT_COMPONENTS: tuple[int, ...] = (0, 1, 2, 3, 4)
"""Action components the chain filters by default: base vx, vy and the three arm joint velocities.
Index 5 (gripper torque) bypasses the chain."""


# --------------------------------------------------------------------------------------------- validation


def _per_dimension(value: Any, name: str, *, finite: bool = True) -> FloatArray:
    """A scalar or 1-D vector parameter as a float array (no NaN; no infinities unless ``finite`` is False)."""
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, np.ndarray) and value.dtype == np.bool_):
        raise ValueError(f"{name} must be a number or a list of numbers, got a boolean {value!r}")
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a number or a list of numbers, got {value!r}") from err
    if array.ndim > 1 or array.size == 0:
        raise ValueError(f"{name} must be a scalar or a non-empty 1-D list (one value per dimension), got {value!r}")
    if np.isnan(array).any() or (finite and not np.isfinite(array).all()):
        raise ValueError(f"{name} must be {'finite' if finite else 'a number, not NaN'}, got {value!r}")
    return array


def _require(valid: BoolArray, name: str, allowed: str, value: Any) -> None:
    if not np.all(valid):
        raise ValueError(f"{name} must be {allowed} in every dimension, got {value!r}")


def _positive_scalar(value: Any, name: str, *, allow_zero: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        allowed = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return number


def _check_width(parameter: FloatArray, name: str, dim: int) -> None:
    if parameter.ndim == 1 and parameter.shape[0] != dim:
        raise ValueError(
            f"{name} has {parameter.shape[0]} values but the commands have {dim} dimensions; "
            f"give a scalar or exactly {dim} values"
        )


def _command_shape(shape: Any) -> tuple[int, ...]:
    if isinstance(shape, np.ndarray) or not isinstance(shape, Sequence) or isinstance(shape, str):
        raise ValueError(
            f"command_shape must be a tuple of ints such as (N, 2, 5), got {shape!r}; pass masks as reset(mask=...)"
        )
    dims = tuple(shape)
    if not dims or not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 0 for n in dims):
        raise ValueError(f"command_shape must be a non-empty tuple of non-negative ints, got {shape!r}")
    if dims[-1] == 0:
        raise ValueError(f"command_shape must have at least one command dimension, got {shape!r}")
    return tuple(int(n) for n in dims)


def _leading_mask(mask: ArrayLike, batch_shape: tuple[int, ...], name: str) -> BoolArray:
    """A boolean mask over a leading part of ``batch_shape``, broadcast to the full batch shape."""
    array = np.asarray(mask)
    if array.dtype != np.bool_:
        raise ValueError(f"{name} must be a boolean array, got dtype {array.dtype}")
    if array.shape != batch_shape[: array.ndim]:
        prefixes = ", ".join(str(batch_shape[:n]) for n in range(len(batch_shape) + 1))
        raise ValueError(f"{name} has shape {array.shape}; allowed: a leading part of the batch shape ({prefixes})")
    expanded = array.reshape(array.shape + (1,) * (len(batch_shape) - array.ndim))
    return np.broadcast_to(expanded, batch_shape)


# ------------------------------------------------------------------------------------------------ filters


class CommandFilter(ABC):
    """A filter on commands shaped ``(*batch, D)``, with state for a fixed command shape.

    ``reset(command_shape)`` allocates the state; ``reset()`` returns all of it to the initial state (or, before
    the first call, leaves the shape to be taken from the first command); ``reset(mask=m)`` resets the rows where
    ``m`` is True.
    """

    name: str = ""

    def __init__(self) -> None:
        self._shape: tuple[int, ...] | None = None

    @property
    def command_shape(self) -> tuple[int, ...] | None:
        """The command shape the state is allocated for (None before the first reset or call)."""
        return self._shape

    def check_dimension(self, dim: int) -> None:
        """Raise ValueError if the per-dimension parameters do not fit commands with ``dim`` components."""

    def reset(self, command_shape: tuple[int, ...] | None = None, *, mask: ArrayLike | None = None) -> None:
        if mask is not None:
            if command_shape is not None:
                raise ValueError("reset takes either command_shape or mask, not both")
            if self._shape is None:
                raise ValueError("reset(mask=...) needs allocated state: call reset(command_shape) or filter once first")
            self._reset_rows(_leading_mask(mask, self._shape[:-1], "mask"))
            return
        if command_shape is None:
            if self._shape is None:
                return
            shape = self._shape
        else:
            shape = _command_shape(command_shape)
        self.check_dimension(shape[-1])
        self._shape = shape
        self._allocate(shape)

    def _prepare(self, command: ArrayLike) -> FloatArray:
        """The command as a float array of the allocated shape (allocating on the first call)."""
        x = np.asarray(command, dtype=np.float64)
        if x.ndim == 0:
            raise ValueError("command must have at least one dimension (the command components)")
        if self._shape is None:
            self.reset(x.shape)
        elif x.shape != self._shape:
            raise ValueError(
                f"{type(self).__name__} was reset for commands of shape {self._shape}, got {x.shape}; "
                "call reset(new_shape) to change it"
            )
        if not np.isfinite(x).all():
            count = int(np.size(x) - np.count_nonzero(np.isfinite(x)))
            raise ValueError(f"command has {count} non-finite entries; sanitise commands before the filters")
        return x

    def _allocate(self, shape: tuple[int, ...]) -> None:
        """Create the state for commands of ``shape`` in its initial value (stateless filters: nothing)."""

    def _reset_rows(self, rows: BoolArray) -> None:
        """Return the state of the batch rows where ``rows`` (batch-shaped) is True to its initial value."""

    @abstractmethod
    def __call__(self, command: ArrayLike) -> FloatArray: ...


class VelocitySaturation(CommandFilter):
    """``y = clip(x, min_velocity, max_velocity)`` per component (nav2 ``velocity_smoother`` bounds).

    ``min_velocity`` defaults to ``-max_velocity``. Both bounds must admit zero (``min <= 0 <= max``): zero is
    the chain's safe state (watchdog stop, deadband), so a bound excluding it would contradict the rest.
    Infinite bounds are allowed (no limit in that dimension). Stateless.
    """

    name = "saturation"

    def __init__(self, max_velocity: ArrayLike, min_velocity: ArrayLike | None = None) -> None:
        super().__init__()
        self.max_velocity = _per_dimension(max_velocity, "max_velocity", finite=False)
        _require(self.max_velocity >= 0.0, "max_velocity", ">= 0", max_velocity)
        if min_velocity is None:
            self.min_velocity = -self.max_velocity
        else:
            self.min_velocity = _per_dimension(min_velocity, "min_velocity", finite=False)
            _require(self.min_velocity <= 0.0, "min_velocity", "<= 0", min_velocity)
        if self.max_velocity.ndim == 1 and self.min_velocity.ndim == 1 and (
            self.max_velocity.shape != self.min_velocity.shape
        ):
            raise ValueError(
                f"min_velocity has {self.min_velocity.shape[0]} values and max_velocity {self.max_velocity.shape[0]}; "
                "give the same number (or a scalar)"
            )

    def check_dimension(self, dim: int) -> None:
        _check_width(self.max_velocity, "max_velocity", dim)
        _check_width(self.min_velocity, "min_velocity", dim)

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        return np.clip(x, self.min_velocity, self.max_velocity)


class AccelerationLimiter(CommandFilter):
    """Rate limit relative to the previous output, with separate acceleration and deceleration magnitudes.

    With ``s = |y_{k-1}|`` and the command measured along the previous output's sign ``sigma``
    (``sigma = +1`` for ``y_{k-1} >= 0``, else ``-1``), the new output is
    ``y_k = sigma * clip(sigma x_k, lo, hi)`` with

    * ``hi = s + a dt`` (speeding up away from zero: at most ``a dt`` per step),
    * ``lo = s - d dt`` if ``s >= d dt`` (slowing down: at most ``d dt`` per step), else
      ``lo = -a (dt - s / d)``: the step reaches zero after ``s / d`` seconds and accelerates the other way for
      the rest of the period.

    So a unit step from rest reaches 1 after ``ceil(1 / (a dt))`` steps, rising by ``a dt`` per step, and a
    return to zero takes ``ceil(1 / (d dt))`` steps. Since ``lo <= s <= hi`` the output always lies between
    ``y_{k-1}`` and ``x_k`` (no overshoot). nav2 writes ``max_decel`` as a negative number; here both are positive
    magnitudes (finite, > 0). ``max_decel`` defaults to ``max_accel``. Initial state: zero.
    """

    name = "accel"

    def __init__(self, dt: float, max_accel: ArrayLike, max_decel: ArrayLike | None = None) -> None:
        super().__init__()
        self.dt = _positive_scalar(dt, "dt")
        self.max_accel = _per_dimension(max_accel, "max_accel")
        _require(self.max_accel > 0.0, "max_accel", "> 0", max_accel)
        if max_decel is None:
            self.max_decel = self.max_accel.copy()
        else:
            self.max_decel = _per_dimension(max_decel, "max_decel")
            _require(self.max_decel > 0.0, "max_decel", "> 0", max_decel)
        self._previous: FloatArray = np.zeros(0)

    def check_dimension(self, dim: int) -> None:
        _check_width(self.max_accel, "max_accel", dim)
        _check_width(self.max_decel, "max_decel", dim)

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._previous = np.zeros(shape)

    def _reset_rows(self, rows: BoolArray) -> None:
        self._previous[rows] = 0.0

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        dt, a, d = self.dt, self.max_accel, self.max_decel
        speed = np.abs(self._previous)
        sign = np.where(self._previous >= 0.0, 1.0, -1.0)
        upper = speed + a * dt
        lower = np.where(speed >= d * dt, speed - d * dt, -a * (dt - speed / d))
        np.multiply(sign, np.clip(sign * x, lower, upper), out=self._previous)
        return self._previous.copy()


class LowPassFilter(CommandFilter):
    """First-order low-pass ``tau y' + y = x``, discretised exactly for a zero-order-hold input.

    Over one period the ODE solution gives ``y_k = y_{k-1} + alpha (x_k - y_{k-1})`` with
    ``alpha = 1 - exp(-dt / tau)`` (computed as ``-expm1(-dt / tau)``), so from ``y_0 = 0`` a unit step
    gives ``y_k = 1 - (1 - alpha)^k = 1 - exp(-k dt / tau)``. Give exactly one of ``time_constant`` (``tau``, s)
    or ``cutoff_hz`` (``f_c``, the -3 dB frequency; ``tau = 1 / (2 pi f_c)``); either may be per-dimension.
    Since ``0 < alpha <= 1`` the output lies between ``y_{k-1}`` and ``x_k``. Initial state: zero.
    """

    name = "lowpass"

    def __init__(self, dt: float, time_constant: ArrayLike | None = None, cutoff_hz: ArrayLike | None = None) -> None:
        super().__init__()
        self.dt = _positive_scalar(dt, "dt")
        if (time_constant is None) == (cutoff_hz is None):
            raise ValueError("give exactly one of time_constant (seconds, > 0) or cutoff_hz (Hz, > 0)")
        self._parameter_name = "time_constant" if time_constant is not None else "cutoff_hz"
        given = time_constant if time_constant is not None else cutoff_hz
        parameter = _per_dimension(given, self._parameter_name)
        _require(parameter > 0.0, self._parameter_name, "> 0", given)
        self.time_constant: FloatArray = parameter if time_constant is not None else 1.0 / (2.0 * np.pi * parameter)
        self.alpha: FloatArray = -np.expm1(-self.dt / self.time_constant)
        self._state: FloatArray = np.zeros(0)

    def check_dimension(self, dim: int) -> None:
        _check_width(self.time_constant, self._parameter_name, dim)

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._state = np.zeros(shape)

    def _reset_rows(self, rows: BoolArray) -> None:
        self._state[rows] = 0.0

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        self._state += self.alpha * (x - self._state)
        return self._state.copy()


class Deadband(CommandFilter):
    """``y = 0`` where ``|x| < deadband``, else ``y = x`` (nav2 ``deadband_velocity``). Stateless."""

    name = "deadband"

    def __init__(self, deadband: ArrayLike) -> None:
        super().__init__()
        self.deadband = _per_dimension(deadband, "deadband")
        _require(self.deadband >= 0.0, "deadband", ">= 0", deadband)

    def check_dimension(self, dim: int) -> None:
        _check_width(self.deadband, "deadband", dim)

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        return np.where(np.abs(x) < self.deadband, 0.0, x)


class FixedLatency(CommandFilter):
    """A FIFO of ``latency_steps = k`` control steps: ``y_t = x_{t-k}``, zeros for ``t < k``.

    The state is a ring buffer of shape ``(k, *batch, D)``; all environments share the write position, so a
    masked reset simply zeros the buffered commands of those rows. ``k = 0`` passes commands through.
    """

    name = "latency"

    def __init__(self, latency_steps: int) -> None:
        super().__init__()
        if isinstance(latency_steps, (bool, np.bool_)) or not isinstance(latency_steps, (int, np.integer)):
            raise ValueError(f"latency_steps must be a non-negative int, got {latency_steps!r}")
        if latency_steps < 0:
            raise ValueError(f"latency_steps must be a non-negative int, got {latency_steps!r}")
        self.latency_steps = int(latency_steps)
        self._buffer: FloatArray = np.zeros(0)
        self._head = 0

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._buffer = np.zeros((self.latency_steps, *shape))
        self._head = 0

    def _reset_rows(self, rows: BoolArray) -> None:
        self._buffer[:, rows] = 0.0

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        if self.latency_steps == 0:
            return x.copy()
        delayed = self._buffer[self._head].copy()
        self._buffer[self._head] = x
        self._head = (self._head + 1) % self.latency_steps
        return delayed


class CommandWatchdog(CommandFilter):
    """Hold the last fresh command for at most ``velocity_timeout`` seconds, then output zero (nav2 name).

    ``fresh`` (boolean, the batch shape or a leading part of it; None means all fresh) says where a new
    command arrived this step. A fresh row outputs its command and restarts its age; a stale row's age grows by
    ``dt`` per step and it outputs its last fresh command while ``age <= velocity_timeout``, zero afterwards:
    after a fresh step it holds for ``floor(velocity_timeout / dt)`` stale steps (the age is counted in whole
    steps, so no rounding drift accumulates). Before any fresh command (and after a reset) the output is zero.
    Stale rows' values are ignored, but like every command they must be finite (e.g. repeat the last one).
    """

    name = "watchdog"

    def __init__(self, dt: float, velocity_timeout: float) -> None:
        super().__init__()
        self.dt = _positive_scalar(dt, "dt")
        self.velocity_timeout = _positive_scalar(velocity_timeout, "velocity_timeout", allow_zero=True)
        self.hold_steps = math.floor(self.velocity_timeout / self.dt + 1e-9)
        self._last: FloatArray = np.zeros(0)
        self._stale_steps: NDArray[np.int64] = np.zeros(0, dtype=np.int64)

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._last = np.zeros(shape)
        self._stale_steps = np.full(shape[:-1], self.hold_steps + 1, dtype=np.int64)

    def _reset_rows(self, rows: BoolArray) -> None:
        self._last[rows] = 0.0
        self._stale_steps[rows] = self.hold_steps + 1

    def __call__(self, command: ArrayLike, fresh: ArrayLike | None = None) -> FloatArray:
        x = self._prepare(command)
        batch_shape = x.shape[:-1]
        arrived = np.ones(batch_shape, dtype=bool) if fresh is None else _leading_mask(fresh, batch_shape, "fresh")
        expired = self.hold_steps + 1
        np.minimum(self._stale_steps + 1, expired, out=self._stale_steps)
        self._stale_steps[arrived] = 0
        np.copyto(self._last, x, where=arrived[..., None])
        alive = (self._stale_steps <= self.hold_steps)[..., None]
        return np.where(alive, self._last, 0.0)


# -------------------------------------------------------------------------------------------------- chain

_FILTER_KEYS: dict[str, tuple[str, ...]] = {
    "saturation": ("max_velocity", "min_velocity"),
    "accel": ("max_accel", "max_decel"),
    "lowpass": ("time_constant", "cutoff_hz"),
    "deadband": ("deadband",),
    "latency": ("latency_steps",),
    "watchdog": ("velocity_timeout",),
}
_REQUIRED_KEYS: dict[str, tuple[str, ...]] = {
    "saturation": ("max_velocity",),
    "accel": ("max_accel",),
    "lowpass": (),
    "deadband": ("deadband",),
    "latency": ("latency_steps",),
    "watchdog": ("velocity_timeout",),
}
_TOP_KEYS = ("dt", "order", "components", *_FILTER_KEYS)


def _build_filter(name: str, params: Mapping[str, Any], dt: float | None) -> CommandFilter:
    if name == "saturation":
        return VelocitySaturation(**params)
    if name == "deadband":
        return Deadband(**params)
    if name == "latency":
        return FixedLatency(**params)
    if dt is None:
        raise ValueError(f"filter {name!r} needs the control period 'dt' (seconds, > 0)")
    if name == "accel":
        return AccelerationLimiter(dt, **params)
    if name == "lowpass":
        return LowPassFilter(dt, **params)
    return CommandWatchdog(dt, **params)


def _components(value: Any) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"'components' must be a non-empty list of action indices, got {value!r}")
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) and i >= 0 for i in value):
        raise ValueError(f"'components' must hold non-negative ints, got {value!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"'components' must not repeat an index, got {value!r}")
    return tuple(int(i) for i in value)


class CommandFilterChain:
    """An ordered list of command filters applied to selected components of the last axis.

    ``chain(command, fresh)`` takes commands shaped ``(*batch, W)`` (e.g. ``(N, 2, 6)`` actions), runs the
    filters in order on ``command[..., components]`` and returns a new array with those components replaced;
    the other components (by default the gripper torque, index 5) pass through unchanged. ``fresh`` goes to
    the watchdog (ignored when the chain has none). A watchdog, if present, must be the first filter (see the
    module docstring). Per-dimension parameters have one value per entry of ``components``.
    """

    def __init__(self, filters: Sequence[CommandFilter], components: Sequence[int] = DEFAULT_COMPONENTS) -> None:
        self.filters: tuple[CommandFilter, ...] = tuple(filters)
        self.components = _components(list(components))
        for position, command_filter in enumerate(self.filters):
            if not isinstance(command_filter, CommandFilter):
                raise ValueError(f"filters[{position}] is {command_filter!r}, not a CommandFilter")
            if isinstance(command_filter, CommandWatchdog) and position != 0:
                raise ValueError(
                    "the watchdog must be the first filter: on stale steps the command carries no new "
                    "information and only the watchdog knows to ignore it"
                )
            command_filter.check_dimension(len(self.components))
        self._index = np.array(self.components, dtype=np.intp)
        self._shape: tuple[int, ...] | None = None

    @property
    def order(self) -> tuple[str, ...]:
        """The filters' names, in the order they run."""
        return tuple(f.name for f in self.filters)

    @property
    def command_shape(self) -> tuple[int, ...] | None:
        return self._shape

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
            config_dt = _positive_scalar(config["dt"], "'dt'")
            if dt is not None and not math.isclose(config_dt, dt, rel_tol=1e-12):
                raise ValueError(f"'dt' = {config_dt} in the config disagrees with the control period dt = {dt}")
            dt = config_dt
        elif dt is not None:
            dt = _positive_scalar(dt, "dt")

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
            return cls(filters, components)
        except ValueError as err:
            raise ValueError(f"'order': {err}") from err

    def reset(self, command_shape: tuple[int, ...] | None = None, *, mask: ArrayLike | None = None) -> None:
        """Allocate for ``(*batch, W)`` commands, reset everything (no argument), or reset rows (``mask=``).

        ``mask`` is boolean over the batch shape or a leading part of it, e.g. ``(N,)`` for episode ends.
        """
        if mask is not None:
            if command_shape is not None:
                raise ValueError("reset takes either command_shape or mask, not both")
            if self._shape is None:
                raise ValueError("reset(mask=...) needs allocated state: call reset(command_shape) or the chain first")
            _leading_mask(mask, self._shape[:-1], "mask")
            for command_filter in self.filters:
                command_filter.reset(mask=mask)
            return
        if command_shape is None:
            if self._shape is None:
                return
            shape = self._shape
        else:
            shape = _command_shape(command_shape)
        width = shape[-1]
        if max(self.components) >= width:
            raise ValueError(
                f"'components' {list(self.components)} index past the command width {width}; "
                f"allowed indices: 0..{width - 1}"
            )
        filtered_shape = (*shape[:-1], len(self.components))
        for command_filter in self.filters:
            command_filter.reset(filtered_shape)
        self._shape = shape

    def __call__(self, command: ArrayLike, fresh: ArrayLike | None = None) -> FloatArray:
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
        output = x.copy()
        y = x[..., self._index]
        for command_filter in self.filters:
            if isinstance(command_filter, CommandWatchdog):
                y = command_filter(y, fresh)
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
    "saturation.max_velocity": "float or list, >= 0 (inf allowed); required",
    "saturation.min_velocity": "float or list, <= 0 (-inf allowed); default -max_velocity",
    "accel.max_accel": "float or list, finite > 0 (units/s^2); required",
    "accel.max_decel": "float or list, finite > 0 (a magnitude); default max_accel",
    "lowpass.time_constant": "float or list, finite > 0 (s); exactly one of time_constant / cutoff_hz",
    "lowpass.cutoff_hz": "float or list, finite > 0 (Hz); tau = 1 / (2 pi cutoff_hz)",
    "deadband.deadband": "float or list, finite >= 0; required",
    "latency.latency_steps": "int >= 0 (control steps); required",
    "watchdog.velocity_timeout": "float, finite >= 0 (s); required",
}
"""The config keys ``CommandFilterChain.from_config`` accepts, with types, ranges and defaults."""
