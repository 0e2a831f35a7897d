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

Per-row parameters (domain randomisation, :mod:`hybrid_transport.deploy.domain_randomization`): the latency's ``delay``,
``jitter`` and ``drop_probability`` and the low-pass's time constant may differ between rows. A full reset (or the
first call) gives every row the configured value; ``set_rows(m, ...)`` then replaces the values of the rows where
``m`` is True (one value per selected row, broadcast over the rest of the batch, e.g. both robots of an
environment), and they hold until the next ``set_rows`` or full reset (a masked reset keeps them). The step itself
works on the per-row arrays with the same arithmetic as on the configured scalars, so rows left at the configured
values filter exactly as before. A latency whose rows may take delays beyond the configured one needs its buffer
sized first: ``reserve(longest)``.

The filters (``dt`` is the control period)
-------------------------------------------
``saturation``  ``y = clip(x, v_min, v_max)``, ``v_min <= 0 <= v_max`` (nav2 ``min_velocity``/``max_velocity``);
                with ``scale_velocities`` a group of components is scaled by one factor instead, keeping the
                direction of motion.
``accel``       rate limit relative to the previous output ``y_{k-1}`` (nav2 ``max_accel``/``max_decel``, both
                given as positive magnitudes here): ``|v|`` may grow by at most ``a dt`` per step and shrink by
                at most ``d dt``; a step that crosses zero spends ``|y_{k-1}| / d`` seconds decelerating and the
                rest of ``dt`` accelerating the other way. ``scale_velocities`` scales a group's change by one
                factor (nav2's ``eta``). ``feedback = "closed_loop"`` (nav2's mode of that name) makes
                ``y_{k-1}`` the command the robot applied (in the environment: the safety filter's output),
                ``"open_loop"`` (default) the limiter's own last output.
``lowpass``     ``y_k = y_{k-1} + alpha (x_k - y_{k-1})``, ``alpha = 1 - exp(-dt / tau)``: the exact
                zero-order-hold discretisation of ``tau y' + y = x``, so a unit step gives
                ``y_k = 1 - exp(-k dt / tau)``. ``tau`` is ``time_constant`` or ``1 / (2 pi cutoff_hz)``.
``deadband``    ``y = 0`` where ``|x| < deadband``, else ``x`` (nav2 ``deadband_velocity``).
``latency``     the link: ``delay`` seconds plus a seeded uniform ``jitter``, commands dropped with
                ``drop_probability``; the output is the period's time average of the newest command arrived,
                so ``delay = k dt`` is ``y_t = x_{t-k}`` and a fractional delay blends two commands.
``watchdog``    holds the last fresh command while its age is at most ``velocity_timeout`` seconds, then
                outputs zero (nav2 ``velocity_timeout``); fresh means "arrived this step": the latency's
                arrivals when it follows the latency, else the caller's ``fresh`` mask.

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
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

DEFAULT_ORDER: tuple[str, ...] = ("latency", "watchdog", "saturation", "lowpass", "accel", "deadband")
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


def _set_rows(array: NDArray[Any], mask: ArrayLike, values: FloatArray, name: str) -> None:
    """``array[mask] = values``: ``mask`` boolean over a leading part of ``array``'s batch (the shape but the last
    axis for per-component arrays), ``values`` one per selected row (M,) or shaped like the selection (M, ...),
    broadcast over the remaining axes."""
    rows = np.asarray(mask)
    _leading_mask(rows, array.shape[: rows.ndim], "mask")
    selected = array[rows].shape
    if values.ndim == 0 or values.shape[0] != selected[0]:
        raise ValueError(f"{name} needs one value per selected row ({selected[0]}), got shape {values.shape}")
    expanded = values.reshape(values.shape + (1,) * (len(selected) - values.ndim))
    try:
        array[rows] = np.broadcast_to(expanded, selected)
    except ValueError as err:
        raise ValueError(f"{name} of shape {values.shape} does not fit the selected rows {selected}") from err


def _row_parameter(value: ArrayLike, name: str, *, allow_zero: bool = True) -> FloatArray:
    """Per-row parameter values as a float array: finite and >= 0 (> 0 unless ``allow_zero``)."""
    array = np.asarray(value, dtype=np.float64)
    if not np.isfinite(array).all() or (array < 0.0).any() or (not allow_zero and (array == 0.0).any()):
        raise ValueError(f"{name} must be finite and {'>= 0' if allow_zero else '> 0'} in every row, got {value!r}")
    return array


def _scale_groups(value: Any, name: str) -> tuple[tuple[int, ...], ...] | None:
    """``scale_velocities``: False (each component on its own), True (all components scaled together) or a
    list of groups of component positions scaled together (e.g. ``[[0, 1], [2, 3, 4]]``: base, arm)."""
    if isinstance(value, (bool, np.bool_)):
        return ((),) if value else None
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"{name} must be a boolean or a non-empty list of lists of component positions, got {value!r}")
    groups = []
    for group in value:
        if isinstance(group, (str, bytes)) or not isinstance(group, Sequence) or not group or not all(
            isinstance(i, (int, np.integer)) and not isinstance(i, bool) and i >= 0 for i in group
        ):
            raise ValueError(f"{name} groups must be non-empty lists of component positions >= 0, got {group!r}")
        groups.append(tuple(int(i) for i in group))
    flat = [i for group in groups for i in group]
    if len(set(flat)) != len(flat):
        raise ValueError(f"{name} lists a component position in more than one group: {value!r}")
    return tuple(groups)


def _check_groups(groups: tuple[tuple[int, ...], ...] | None, name: str, dim: int) -> None:
    if groups is not None and any(i >= dim for group in groups for i in group):
        raise ValueError(f"{name} names a component position past the {dim} filtered components: allowed 0..{dim - 1}")


def _group_minimum(ratio: FloatArray, groups: tuple[tuple[int, ...], ...]) -> FloatArray:
    """Each group's smallest ratio, written to every member (an empty group means all components)."""
    eta = np.ones_like(ratio)
    for group in groups:
        index = list(group) if group else slice(None)
        eta[..., index] = ratio[..., index].min(axis=-1, keepdims=True)
    return eta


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

    ``scale_velocities`` (nav2's name): where one component exceeds its bound, the components of its group are
    all multiplied by the one factor that brings the worst of them onto its bound, so the direction of motion
    is kept (``True``: all components form one group; a list: groups of component positions).
    """

    name = "saturation"

    def __init__(
        self, max_velocity: ArrayLike, min_velocity: ArrayLike | None = None, scale_velocities: Any = False
    ) -> None:
        super().__init__()
        self.scale_groups = _scale_groups(scale_velocities, "scale_velocities")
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
        _check_groups(self.scale_groups, "scale_velocities", dim)

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        clipped = np.clip(x, self.min_velocity, self.max_velocity)
        if self.scale_groups is None:
            return clipped
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(clipped != x, clipped / x, 1.0)
        return x * _group_minimum(ratio, self.scale_groups)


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

    ``scale_velocities`` (nav2's name; groups as for the saturation): the change ``x_k - y_{k-1}`` of a group
    is multiplied by the smallest fraction of it that any member's limit allows, ``y_k = y_{k-1} + eta (x_k -
    y_{k-1})``, so the change keeps its direction (from rest: the direction of motion) and every member stays
    within its own limit. Feedback: the previous output ``y_{k-1}`` is this filter's own last output (open
    loop) unless :meth:`set_previous` replaced it with the command the robot actually applied (closed loop).
    """

    name = "accel"

    def __init__(
        self, dt: float, max_accel: ArrayLike, max_decel: ArrayLike | None = None, scale_velocities: Any = False
    ) -> None:
        super().__init__()
        self.scale_groups = _scale_groups(scale_velocities, "scale_velocities")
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
        _check_groups(self.scale_groups, "scale_velocities", dim)

    def set_previous(self, applied: ArrayLike) -> None:
        """Closed-loop feedback: limit the next step relative to ``applied`` (the command the robot applied)."""
        if self._shape is None:
            raise ValueError("set_previous needs allocated state: call reset(command_shape) first")
        value = np.asarray(applied, dtype=np.float64)
        if value.shape != self._shape or not np.isfinite(value).all():
            raise ValueError(f"applied command must be finite with shape {self._shape}, got shape {value.shape}")
        self._previous[...] = value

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
        limited = sign * np.clip(sign * x, lower, upper)
        if self.scale_groups is not None:
            change, allowed = x - self._previous, limited - self._previous
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(limited != x, allowed / change, 1.0)
            limited = self._previous + _group_minimum(ratio, self.scale_groups) * change
        self._previous[...] = limited
        return limited.copy()


class LowPassFilter(CommandFilter):
    """First-order low-pass ``tau y' + y = x``, discretised exactly for a zero-order-hold input.

    Over one period the ODE solution gives ``y_k = y_{k-1} + alpha (x_k - y_{k-1})`` with
    ``alpha = 1 - exp(-dt / tau)`` (computed as ``-expm1(-dt / tau)``), so from ``y_0 = 0`` a unit step
    gives ``y_k = 1 - (1 - alpha)^k = 1 - exp(-k dt / tau)``. Give exactly one of ``time_constant`` (``tau``, s)
    or ``cutoff_hz`` (``f_c``, the -3 dB frequency; ``tau = 1 / (2 pi f_c)``); either may be per-dimension.
    Since ``0 < alpha <= 1`` the output lies between ``y_{k-1}`` and ``x_k``. Initial state: zero. Per row
    (module docstring): ``set_rows`` gives rows their own ``tau`` and so their own ``alpha``.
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
        self._row_alpha: FloatArray = np.zeros(0)

    def check_dimension(self, dim: int) -> None:
        _check_width(self.time_constant, self._parameter_name, dim)

    def set_rows(self, mask: ArrayLike, time_constant: ArrayLike) -> None:
        """Rows ``mask`` (leading batch mask) filter with time constants ``time_constant`` (s, > 0): one per selected
        row (every component) or (M, D); ``alpha = 1 - exp(-dt / tau)`` as for the configured one."""
        if self._shape is None:
            raise ValueError("set_rows needs allocated state: call reset(command_shape) or filter once first")
        tau = _row_parameter(time_constant, "time_constant", allow_zero=False)
        _set_rows(self._row_alpha, mask, -np.expm1(-self.dt / tau), "time_constant")

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._state = np.zeros(shape)
        self._row_alpha = np.broadcast_to(self.alpha, shape).copy()

    def _reset_rows(self, rows: BoolArray) -> None:
        self._state[rows] = 0.0

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        self._state += self._row_alpha * (x - self._state)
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


class CommandLatency(CommandFilter):
    """The link from controller to robot: a delay in seconds, jitter, dropped commands (seeded).

    Order of operations for the command ``x_n`` sent at ``t_n = n dt`` (``dt`` the control period):

    1. it arrives at ``t_n + delay + u_n jitter``, ``u_n ~ U[0, 1)``, or never: where it was not sent (``sent``
       False, e.g. an invalid action) or it is dropped (probability ``drop_probability``);
    2. the robot holds the newest command that has arrived (the one sent last; an older command arriving after
       a newer one is stale and ignored, as with sequence-numbered messages);
    3. the output for the period ``[t_n, t_n + dt)`` is the time average of the held command over that period.

    So ``delay = k dt`` gives ``y_n = x_{n-k}`` exactly, and ``delay = (k + f) dt`` with ``0 < f < 1`` gives
    ``y_n = f x_{n-k-1} + (1 - f) x_{n-k}``: the command switches ``f dt`` into the period. Before anything
    arrives (and after a reset) the held command is zero. ``arrived`` (batch-shaped, after each call) says where
    a new command arrived during the period: it is what a robot-side watchdog placed right after this filter
    sees as fresh. The draws come from ``numpy.random.default_rng(seed)``, restarted by a full ``reset``, so a
    run is reproducible; a masked reset forgets the rows' commands in flight without restarting the draws.

    Per row (module docstring): ``set_rows`` gives rows their own ``delay``, ``jitter`` and ``drop_probability``;
    the arrival of row r's command is ``t_n + delay_r + u_n jitter_r`` and it is dropped where ``v_n <
    drop_probability_r`` (``u_n``, ``v_n`` the same batch-wide draws as with one configuration). The buffer holds
    commands for ``delay + jitter`` up to the configured sum, or up to ``reserve(longest)``.
    """

    name = "latency"

    def __init__(self, dt: float, delay: float, jitter: float = 0.0, drop_probability: float = 0.0,
                 seed: int = 0) -> None:
        super().__init__()
        self.dt = _positive_scalar(dt, "dt")
        self.delay = _positive_scalar(delay, "delay", allow_zero=True)
        self.jitter = _positive_scalar(jitter, "jitter", allow_zero=True)
        drop = _positive_scalar(drop_probability, "drop_probability", allow_zero=True)
        if drop >= 1.0:
            raise ValueError(f"drop_probability must be in [0, 1), got {drop_probability!r}")
        self.drop_probability = drop
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        self.seed = int(seed)
        # delays in control periods, rounded so that e.g. 0.15 s / 0.05 s is exactly 3 periods
        self._delay_periods = round(self.delay / self.dt, 9)
        self._jitter_periods = round(self.jitter / self.dt, 9)
        # a command sent at n arrives before n + ceil(delay + jitter) + 1: the buffer keeps that many and the newest
        self._slots = math.ceil(self._delay_periods + self._jitter_periods) + 2
        self.arrived: BoolArray = np.zeros(0, dtype=bool)

    @property
    def longest(self) -> float:
        """The longest ``delay + jitter`` (s) a row may take: the configured one or what :meth:`reserve` made room
        for."""
        return (self._slots - 2) * self.dt

    def reserve(self, longest: float) -> None:
        """Make room for rows whose ``delay + jitter`` reaches ``longest`` seconds; allocated state is reset."""
        periods = round(_positive_scalar(longest, "longest", allow_zero=True) / self.dt, 9)
        self._slots = max(self._slots, math.ceil(periods) + 2)
        if self._shape is not None:
            self.reset(self._shape)

    def set_rows(self, mask: ArrayLike, *, delay: ArrayLike | None = None, jitter: ArrayLike | None = None,
                 drop_probability: ArrayLike | None = None) -> None:
        """Rows ``mask`` (leading batch mask) take these link parameters (one value per selected row; the ones left
        out keep their values); a row's ``delay + jitter`` must fit :attr:`longest`."""
        if self._shape is None:
            raise ValueError("set_rows needs allocated state: call reset(command_shape) or filter once first")
        delays, jitters = self._row_delay.copy(), self._row_jitter.copy()
        if delay is not None:
            _set_rows(delays, mask, np.round(_row_parameter(delay, "delay") / self.dt, 9), "delay")
        if jitter is not None:
            _set_rows(jitters, mask, np.round(_row_parameter(jitter, "jitter") / self.dt, 9), "jitter")
        if (np.ceil(delays + jitters) + 2 > self._slots).any():
            raise ValueError(f"a row's delay + jitter exceeds the {self.longest:g} s the buffer holds; reserve() first")
        if drop_probability is not None:
            drops = _row_parameter(drop_probability, "drop_probability")
            if (drops >= 1.0).any():
                raise ValueError(f"drop_probability must be in [0, 1) in every row, got {drop_probability!r}")
            _set_rows(self._row_drop, mask, drops, "drop_probability")
        self._row_delay, self._row_jitter = delays, jitters

    @property
    def row_parameters(self) -> dict[str, FloatArray]:
        """Each row's ``delay``, ``jitter`` (s) and ``drop_probability``, batch-shaped."""
        return {"delay": self._row_delay * self.dt, "jitter": self._row_jitter * self.dt,
                "drop_probability": self._row_drop.copy()}

    def _allocate(self, shape: tuple[int, ...]) -> None:
        batch = shape[:-1]
        self._rng = np.random.default_rng(self.seed)
        self._values = np.zeros((self._slots, *shape))
        self._arrival = np.full((self._slots, *batch), np.inf)
        self._sequence = np.full((self._slots, *batch), -1, dtype=np.int64)
        self._held = np.zeros(shape)
        self._held_sequence = np.full(batch, -1, dtype=np.int64)
        self._step = 0
        self.arrived = np.zeros(batch, dtype=bool)
        self._row_delay = np.full(batch, self._delay_periods)
        self._row_jitter = np.full(batch, self._jitter_periods)
        self._row_drop = np.full(batch, self.drop_probability)

    def _reset_rows(self, rows: BoolArray) -> None:
        self._arrival[:, rows] = np.inf
        self._sequence[:, rows] = -1
        self._held[rows] = 0.0
        self._held_sequence[rows] = -1

    def __call__(self, command: ArrayLike, sent: ArrayLike | None = None) -> FloatArray:
        x = self._prepare(command)
        batch = x.shape[:-1]
        sent_mask = np.ones(batch, dtype=bool) if sent is None else _leading_mask(sent, batch, "fresh")
        n = self._step
        arrival = n + self._row_delay + self._row_jitter * self._rng.random(batch)
        if self._row_drop.any():
            sent_mask = sent_mask & (self._rng.random(batch) >= self._row_drop)
        slot = n % self._slots
        self._values[slot] = x
        self._arrival[slot] = np.where(sent_mask, arrival, np.inf)
        self._sequence[slot] = n
        # walk the period's arrivals in time order, integrating the held command between them
        order = np.argsort(self._arrival, axis=0, kind="stable")
        times = np.take_along_axis(self._arrival, order, axis=0)
        sequences = np.take_along_axis(self._sequence, order, axis=0)
        total = np.zeros_like(x)
        since = np.full(batch, float(n))
        arrived = np.zeros(batch, dtype=bool)
        for i in range(self._slots):
            time = times[i]
            newer = (time >= n) & (time < n + 1) & (sequences[i] > self._held_sequence)
            if not newer.any():
                continue
            value = np.take_along_axis(self._values, order[i][None, ..., None], axis=0)[0]
            gap = np.where(newer, time, since) - since  # zero where nothing newer arrived (time may be inf)
            total += self._held * gap[..., None]
            np.copyto(self._held, value, where=newer[..., None])
            self._held_sequence[newer] = sequences[i][newer]
            since = np.where(newer, time, since)
            arrived |= newer
        total += self._held * (n + 1 - since)[..., None]
        self._step = n + 1
        self.arrived = arrived
        return total


class CommandWatchdog(CommandFilter):
    """Hold the last fresh command for at most ``velocity_timeout`` seconds, then output zero (nav2 name).

    ``fresh`` (boolean, the batch shape or a leading part of it; None means all fresh) says where a new
    command arrived this step. A fresh row outputs its command and restarts its age; a stale row's age grows by
    ``dt`` per step and it outputs its last fresh command while ``age <= velocity_timeout``, zero afterwards:
    after a fresh step it holds for ``floor(velocity_timeout / dt)`` stale steps (the age is counted in whole
    steps, so no rounding drift accumulates). Before any fresh command (and after a reset) the output is zero.
    Stale rows' values are ignored, but like every command they must be finite (e.g. repeat the last one).
    ``fired`` (batch-shaped, after each call) marks the rows it is stopping because their last command timed
    out (not rows that never had one since the reset).
    """

    name = "watchdog"

    def __init__(self, dt: float, velocity_timeout: float) -> None:
        super().__init__()
        self.dt = _positive_scalar(dt, "dt")
        self.velocity_timeout = _positive_scalar(velocity_timeout, "velocity_timeout", allow_zero=True)
        self.hold_steps = math.floor(self.velocity_timeout / self.dt + 1e-9)
        self._last: FloatArray = np.zeros(0)
        self._stale_steps: NDArray[np.int64] = np.zeros(0, dtype=np.int64)
        self._ever: BoolArray = np.zeros(0, dtype=bool)
        self.fired: BoolArray = np.zeros(0, dtype=bool)

    def _allocate(self, shape: tuple[int, ...]) -> None:
        self._last = np.zeros(shape)
        self._stale_steps = np.full(shape[:-1], self.hold_steps + 1, dtype=np.int64)
        self._ever = np.zeros(shape[:-1], dtype=bool)
        self.fired = np.zeros(shape[:-1], dtype=bool)

    def _reset_rows(self, rows: BoolArray) -> None:
        self._last[rows] = 0.0
        self._stale_steps[rows] = self.hold_steps + 1
        self._ever[rows] = False
        self.fired[rows] = False

    def __call__(self, command: ArrayLike, fresh: ArrayLike | None = None) -> FloatArray:
        x = self._prepare(command)
        batch_shape = x.shape[:-1]
        arrived = np.ones(batch_shape, dtype=bool) if fresh is None else _leading_mask(fresh, batch_shape, "fresh")
        expired = self.hold_steps + 1
        np.minimum(self._stale_steps + 1, expired, out=self._stale_steps)
        self._stale_steps[arrived] = 0
        np.copyto(self._last, x, where=arrived[..., None])
        self._ever |= arrived
        alive = self._stale_steps <= self.hold_steps
        self.fired = self._ever & ~alive
        return np.where(alive[..., None], self._last, 0.0)


# -------------------------------------------------------------------------------------------------- chain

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


class CommandFilterChain:
    """An ordered list of command filters applied to selected components of the last axis.

    ``chain(command, fresh)`` takes commands shaped ``(*batch, W)`` (e.g. ``(N, 2, 6)`` actions), runs the
    filters in order on ``command[..., components]`` and returns a new array with those components replaced;
    the other components (by default the gripper torque, index 5) pass through unchanged. ``fresh`` (where
    the controller sent a command this step) goes to the latency, if the chain has one, else to the watchdog.
    A watchdog, if present, must be the first filter or come right after the latency, where it sees the
    latency's arrivals as fresh (see the module docstring). Per-dimension parameters have one value per entry
    of ``components``. ``feedback = "closed_loop"`` needs ``applied`` at every call (the command the robot
    applied at the previous step, zeros at the start, at least ``max(components) + 1`` wide); the
    acceleration limiter then starts from it. ``"open_loop"`` ignores ``applied``. ``watchdog_fired`` (batch-shaped) is the watchdog's report of the last call.
    """

    def __init__(
        self,
        filters: Sequence[CommandFilter],
        components: Sequence[int] = DEFAULT_COMPONENTS,
        feedback: str = "open_loop",
    ) -> None:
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
        self._shape: tuple[int, ...] | None = None

    @property
    def order(self) -> tuple[str, ...]:
        """The filters' names, in the order they run."""
        return tuple(f.name for f in self.filters)

    @property
    def command_shape(self) -> tuple[int, ...] | None:
        return self._shape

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
            self.watchdog_fired[_leading_mask(mask, self._shape[:-1], "mask")] = False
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
        self.watchdog_fired = np.zeros(shape[:-1], dtype=bool)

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
