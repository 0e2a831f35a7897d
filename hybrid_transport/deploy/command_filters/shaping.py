"""Filters that shape a velocity command on the robot: saturation, acceleration limit, low-pass, deadband.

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
                zero-order-hold discretization of ``tau y' + y = x``, so a unit step gives
                ``y_k = 1 - exp(-k dt / tau)``. ``tau`` is ``time_constant`` or ``1 / (2 pi cutoff_hz)``.
``deadband``    ``y = 0`` where ``|x| < deadband``, else ``x`` (nav2 ``deadband_velocity``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from hybrid_transport.deploy.command_filters.base import CommandFilter
from hybrid_transport.deploy.command_filters.checks import (
    BoolArray,
    FloatArray,
    assign_rows,
    check_width,
    per_dimension,
    positive_scalar,
    require,
    row_parameter,
)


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
        self.max_velocity = per_dimension(max_velocity, "max_velocity", finite=False)
        require(self.max_velocity >= 0.0, "max_velocity", ">= 0", max_velocity)
        if min_velocity is None:
            self.min_velocity = -self.max_velocity
        else:
            self.min_velocity = per_dimension(min_velocity, "min_velocity", finite=False)
            require(self.min_velocity <= 0.0, "min_velocity", "<= 0", min_velocity)
        if self.max_velocity.ndim == 1 and self.min_velocity.ndim == 1 and (
            self.max_velocity.shape != self.min_velocity.shape
        ):
            raise ValueError(
                f"min_velocity has {self.min_velocity.shape[0]} values and max_velocity {self.max_velocity.shape[0]}; "
                "give the same number (or a scalar)"
            )

    def check_dimension(self, dim: int) -> None:
        check_width(self.max_velocity, "max_velocity", dim)
        check_width(self.min_velocity, "min_velocity", dim)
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
        self.dt = positive_scalar(dt, "dt")
        self.max_accel = per_dimension(max_accel, "max_accel")
        require(self.max_accel > 0.0, "max_accel", "> 0", max_accel)
        if max_decel is None:
            self.max_decel = self.max_accel.copy()
        else:
            self.max_decel = per_dimension(max_decel, "max_decel")
            require(self.max_decel > 0.0, "max_decel", "> 0", max_decel)
        self._previous: FloatArray = np.zeros(0)

    def check_dimension(self, dim: int) -> None:
        check_width(self.max_accel, "max_accel", dim)
        check_width(self.max_decel, "max_decel", dim)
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
    """First-order low-pass ``tau y' + y = x``, discretized exactly for a zero-order-hold input.

    Over one period the ODE solution gives ``y_k = y_{k-1} + alpha (x_k - y_{k-1})`` with
    ``alpha = 1 - exp(-dt / tau)`` (computed as ``-expm1(-dt / tau)``), so from ``y_0 = 0`` a unit step
    gives ``y_k = 1 - (1 - alpha)^k = 1 - exp(-k dt / tau)``. Give exactly one of ``time_constant`` (``tau``, s)
    or ``cutoff_hz`` (``f_c``, the -3 dB frequency; ``tau = 1 / (2 pi f_c)``); either may be per-dimension.
    Since ``0 < alpha <= 1`` the output lies between ``y_{k-1}`` and ``x_k``. Initial state: zero. Per row
    (:mod:`hybrid_transport.deploy.command_filters.base`): ``set_rows`` gives rows their own ``tau`` and so their
    own ``alpha``.
    """

    name = "lowpass"

    def __init__(self, dt: float, time_constant: ArrayLike | None = None, cutoff_hz: ArrayLike | None = None) -> None:
        super().__init__()
        self.dt = positive_scalar(dt, "dt")
        if (time_constant is None) == (cutoff_hz is None):
            raise ValueError("give exactly one of time_constant (seconds, > 0) or cutoff_hz (Hz, > 0)")
        self._parameter_name = "time_constant" if time_constant is not None else "cutoff_hz"
        given = time_constant if time_constant is not None else cutoff_hz
        parameter = per_dimension(given, self._parameter_name)
        require(parameter > 0.0, self._parameter_name, "> 0", given)
        self.time_constant: FloatArray = parameter if time_constant is not None else 1.0 / (2.0 * np.pi * parameter)
        self.alpha: FloatArray = -np.expm1(-self.dt / self.time_constant)
        self._state: FloatArray = np.zeros(0)
        self._row_alpha: FloatArray = np.zeros(0)

    def check_dimension(self, dim: int) -> None:
        check_width(self.time_constant, self._parameter_name, dim)

    def set_rows(self, mask: ArrayLike, time_constant: ArrayLike) -> None:
        """Rows ``mask`` (leading batch mask) filter with time constants ``time_constant`` (s, > 0): one per selected
        row (every component) or (M, D); ``alpha = 1 - exp(-dt / tau)`` as for the configured one."""
        if self._shape is None:
            raise ValueError("set_rows needs allocated state: call reset(command_shape) or filter once first")
        tau = row_parameter(time_constant, "time_constant", allow_zero=False)
        assign_rows(self._row_alpha, mask, -np.expm1(-self.dt / tau), "time_constant")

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
        self.deadband = per_dimension(deadband, "deadband")
        require(self.deadband >= 0.0, "deadband", ">= 0", deadband)

    def check_dimension(self, dim: int) -> None:
        check_width(self.deadband, "deadband", dim)

    def __call__(self, command: ArrayLike) -> FloatArray:
        x = self._prepare(command)
        return np.where(np.abs(x) < self.deadband, 0.0, x)
