"""The command filters' base: state for one command shape, whole and masked resets, per-row parameters.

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

Per-row parameters
------------------
Domain randomization (:mod:`hybrid_transport.deploy.domain_randomization`): the latency's ``delay``,
``jitter`` and ``drop_probability`` and the low-pass's time constant may differ between rows. A full reset (or the
first call) gives every row the configured value; ``set_rows(m, ...)`` then replaces the values of the rows where
``m`` is True (one value per selected row, broadcast over the rest of the batch, e.g. both robots of an
environment), and they hold until the next ``set_rows`` or full reset (a masked reset keeps them). The step itself
works on the per-row arrays with the same arithmetic as on the configured scalars, so rows left at the configured
values filter exactly as before. A latency whose rows may take delays beyond the configured one needs its buffer
sized first: ``reserve(longest)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike

from hybrid_transport.deploy.command_filters.checks import BoolArray, FloatArray, leading_mask, valid_command_shape


class ShapedState:
    """State for a fixed command shape ``(*batch, D)``: the shape-and-mask protocol of the filters and the chain.

    ``reset(command_shape)`` allocates the state; ``reset()`` returns all of it to the initial state (or, before
    the first call, leaves the shape to be taken from the first command); ``reset(mask=m)`` resets the rows where
    ``m`` is True. Subclasses say what fits (``check_dimension``), what the state is (``_allocate``) and how a
    row returns to its initial value (``_reset_rows``).
    """

    _first_call: str = "filter once"
    """What allocates the state besides ``reset(command_shape)`` (named by the error of an early masked reset)."""

    def __init__(self) -> None:
        self._shape: tuple[int, ...] | None = None

    @property
    def command_shape(self) -> tuple[int, ...] | None:
        """The command shape the state is allocated for (None before the first reset or call)."""
        return self._shape

    def check_dimension(self, dim: int) -> None:
        """Raise ValueError if the per-dimension parameters do not fit commands with ``dim`` components."""

    def reset(self, command_shape: tuple[int, ...] | None = None, *, mask: ArrayLike | None = None) -> None:
        """Allocate for ``(*batch, D)`` commands, reset everything (no argument), or reset rows (``mask=``).

        ``mask`` is boolean over the batch shape or a leading part of it, e.g. ``(N,)`` for episode ends.
        """
        if mask is not None:
            if command_shape is not None:
                raise ValueError("reset takes either command_shape or mask, not both")
            if self._shape is None:
                raise ValueError(
                    f"reset(mask=...) needs allocated state: call reset(command_shape) or {self._first_call} first"
                )
            self._reset_rows(leading_mask(mask, self._shape[:-1], "mask"))
            return
        if command_shape is None:
            if self._shape is None:
                return
            shape = self._shape
        else:
            shape = valid_command_shape(command_shape)
        self.check_dimension(shape[-1])
        self._shape = shape
        self._allocate(shape)

    def _allocate(self, shape: tuple[int, ...]) -> None:
        """Create the state for commands of ``shape`` in its initial value (stateless filters: nothing)."""

    def _reset_rows(self, rows: BoolArray) -> None:
        """Return the state of the batch rows where ``rows`` (batch-shaped) is True to its initial value."""


class CommandFilter(ShapedState, ABC):
    """A filter on commands shaped ``(*batch, D)``, with state for a fixed command shape (see :class:`ShapedState`)."""

    name: str = ""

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

    @abstractmethod
    def __call__(self, command: ArrayLike) -> FloatArray: ...
