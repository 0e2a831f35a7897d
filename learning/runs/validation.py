"""Validation of training configurations with the scenario files' own validator.

The configuration dataclasses of training (:class:`learning.ppo.mappo.PPOSettings`, the sections of
:mod:`learning.runs.experiment`) declare their keys, types and ranges the way scenario sections do
(:mod:`hybrid_transport.config.schema`): a field's annotation is its type, ``metadata=bounded(lo, hi)`` its
allowed interval, ``metadata=one_of(...)`` its allowed values. This module applies that module's checks to them
and reports a failure as an :class:`ExperimentError` naming the key (``mappo.clip_eps``) and what is allowed, for
a table read from an experiment file (:func:`parse_section`) and for a configuration built in code
(:func:`check_fields`). An ExperimentError is an :class:`~hybrid_transport.config.schema.InputError`: the
command line prints it as one line and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from hybrid_transport.config.schema import ScenarioError, check_bounds, convert


class ExperimentError(ScenarioError):
    """An experiment file or a training configuration is malformed; the message names the key."""


def _as_experiment_error(error: ScenarioError) -> ExperimentError:
    return ExperimentError(str(error).replace("scenario key", "experiment key"))


def check_fields(instance: Any, path: str) -> None:
    """Check every field of a dataclass instance against its annotation, range and choices."""
    hints = typing.get_type_hints(type(instance))
    for f in dataclasses.fields(instance):
        key = f"{path}.{f.name}"
        value = getattr(instance, f.name)
        try:
            # what the file would have held: tuples as lists
            convert(list(value) if isinstance(value, tuple) else value, hints[f.name], key)
            check_bounds(value, f.metadata, key)
        except ScenarioError as error:
            raise _as_experiment_error(error) from None


def parse_section(cls: type, table: Any, path: str, default: Any | None = None) -> Any:
    """An instance of dataclass ``cls`` from an experiment file's ``table`` at ``path``: unknown keys, wrong
    types and values out of range are refused naming the key; keys the table omits keep ``default``'s values
    (or the class defaults)."""
    if not isinstance(table, dict):
        raise ExperimentError(f"experiment key '{path}' must be a table, got {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ExperimentError(
            f"unknown experiment key '{path}.{unknown[0]}'; allowed in [{path}]: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls)
    given = {}
    for name, value in table.items():
        key = f"{path}.{name}"
        try:
            given[name] = convert(value, hints[name], key)
            check_bounds(given[name], fields[name].metadata, key)
        except ScenarioError as error:
            raise _as_experiment_error(error) from None
    return dataclasses.replace(default, **given) if default is not None else cls(**given)
