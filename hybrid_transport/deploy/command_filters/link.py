"""The link between the controller and the robot: latency (delay, jitter, drops) and the robot's watchdog.

The filters (``dt`` is the control period)
-------------------------------------------
``latency``     the link: ``delay`` seconds plus a seeded uniform ``jitter``, commands dropped with
                ``drop_probability``; the output is the period's time average of the newest command arrived,
                so ``delay = k dt`` is ``y_t = x_{t-k}`` and a fractional delay blends two commands.
``watchdog``    holds the last fresh command while its age is at most ``velocity_timeout`` seconds, then
                outputs zero (nav2 ``velocity_timeout``); fresh means "arrived this step": the latency's
                arrivals when it follows the latency, else the caller's ``fresh`` mask.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid_transport.deploy.command_filters.base import CommandFilter
from hybrid_transport.deploy.command_filters.checks import (
    BoolArray,
    FloatArray,
    assign_rows,
    leading_mask,
    positive_scalar,
    row_parameter,
)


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

    Per row (:mod:`hybrid_transport.deploy.command_filters.base`): ``set_rows`` gives rows their own ``delay``,
    ``jitter`` and ``drop_probability``; the arrival of row r's command is ``t_n + delay_r + u_n jitter_r`` and it
    is dropped where ``v_n < drop_probability_r`` (``u_n``, ``v_n`` the same batch-wide draws as with one
    configuration). The buffer holds commands for ``delay + jitter`` up to the configured sum, or up to
    ``reserve(longest)``.
    """

    name = "latency"

    def __init__(self, dt: float, delay: float, jitter: float = 0.0, drop_probability: float = 0.0,
                 seed: int = 0) -> None:
        super().__init__()
        self.dt = positive_scalar(dt, "dt")
        self.delay = positive_scalar(delay, "delay", allow_zero=True)
        self.jitter = positive_scalar(jitter, "jitter", allow_zero=True)
        drop = positive_scalar(drop_probability, "drop_probability", allow_zero=True)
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
        periods = round(positive_scalar(longest, "longest", allow_zero=True) / self.dt, 9)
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
            assign_rows(delays, mask, np.round(row_parameter(delay, "delay") / self.dt, 9), "delay")
        if jitter is not None:
            assign_rows(jitters, mask, np.round(row_parameter(jitter, "jitter") / self.dt, 9), "jitter")
        if (np.ceil(delays + jitters) + 2 > self._slots).any():
            raise ValueError(f"a row's delay + jitter exceeds the {self.longest:g} s the buffer holds; reserve() first")
        if drop_probability is not None:
            drops = row_parameter(drop_probability, "drop_probability")
            if (drops >= 1.0).any():
                raise ValueError(f"drop_probability must be in [0, 1) in every row, got {drop_probability!r}")
            assign_rows(self._row_drop, mask, drops, "drop_probability")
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
        sent_mask = np.ones(batch, dtype=bool) if sent is None else leading_mask(sent, batch, "fresh")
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
        self.dt = positive_scalar(dt, "dt")
        self.velocity_timeout = positive_scalar(velocity_timeout, "velocity_timeout", allow_zero=True)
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
        arrived = np.ones(batch_shape, dtype=bool) if fresh is None else leading_mask(fresh, batch_shape, "fresh")
        expired = self.hold_steps + 1
        np.minimum(self._stale_steps + 1, expired, out=self._stale_steps)
        self._stale_steps[arrived] = 0
        np.copyto(self._last, x, where=arrived[..., None])
        self._ever |= arrived
        alive = self._stale_steps <= self.hold_steps
        self.fired = self._ever & ~alive
        return np.where(alive[..., None], self._last, 0.0)
