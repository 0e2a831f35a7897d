"""Validation helpers of the command filters: parameters, command shapes, masks and per-row values.

Every check raises ``ValueError`` with a message naming the offending argument and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def per_dimension(value: Any, name: str, *, finite: bool = True) -> FloatArray:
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


def require(valid: BoolArray, name: str, allowed: str, value: Any) -> None:
    if not np.all(valid):
        raise ValueError(f"{name} must be {allowed} in every dimension, got {value!r}")


def positive_scalar(value: Any, name: str, *, allow_zero: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        allowed = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return number


def check_width(parameter: FloatArray, name: str, dim: int) -> None:
    if parameter.ndim == 1 and parameter.shape[0] != dim:
        raise ValueError(
            f"{name} has {parameter.shape[0]} values but the commands have {dim} dimensions; "
            f"give a scalar or exactly {dim} values"
        )


def valid_command_shape(shape: Any) -> tuple[int, ...]:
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


def leading_mask(mask: ArrayLike, batch_shape: tuple[int, ...], name: str) -> BoolArray:
    """A boolean mask over a leading part of ``batch_shape``, broadcast to the full batch shape."""
    array = np.asarray(mask)
    if array.dtype != np.bool_:
        raise ValueError(f"{name} must be a boolean array, got dtype {array.dtype}")
    if array.shape != batch_shape[: array.ndim]:
        prefixes = ", ".join(str(batch_shape[:n]) for n in range(len(batch_shape) + 1))
        raise ValueError(f"{name} has shape {array.shape}; allowed: a leading part of the batch shape ({prefixes})")
    expanded = array.reshape(array.shape + (1,) * (len(batch_shape) - array.ndim))
    return np.broadcast_to(expanded, batch_shape)


def assign_rows(array: NDArray[Any], mask: ArrayLike, values: FloatArray, name: str) -> None:
    """``array[mask] = values``: ``mask`` boolean over a leading part of ``array``'s batch (the shape but the last
    axis for per-component arrays), ``values`` one per selected row (M,) or shaped like the selection (M, ...),
    broadcast over the remaining axes."""
    rows = np.asarray(mask)
    leading_mask(rows, array.shape[: rows.ndim], "mask")
    selected = array[rows].shape
    if values.ndim == 0 or values.shape[0] != selected[0]:
        raise ValueError(f"{name} needs one value per selected row ({selected[0]}), got shape {values.shape}")
    expanded = values.reshape(values.shape + (1,) * (len(selected) - values.ndim))
    try:
        array[rows] = np.broadcast_to(expanded, selected)
    except ValueError as err:
        raise ValueError(f"{name} of shape {values.shape} does not fit the selected rows {selected}") from err


def row_parameter(value: ArrayLike, name: str, *, allow_zero: bool = True) -> FloatArray:
    """Per-row parameter values as a float array: finite and >= 0 (> 0 unless ``allow_zero``)."""
    array = np.asarray(value, dtype=np.float64)
    if not np.isfinite(array).all() or (array < 0.0).any() or (not allow_zero and (array == 0.0).any()):
        raise ValueError(f"{name} must be finite and {'>= 0' if allow_zero else '> 0'} in every row, got {value!r}")
    return array
