"""Typed, bounded tables of a scenario file: a frozen dataclass declares the keys a table may hold.

A field's annotation is its type: ``float`` (a finite number), ``int``, ``bool``, ``str``, ``dict``,
``tuple[float, ...]`` (a list), ``tuple[float, float]`` (a list of exactly that length) or a union such as
``float | tuple[float, ...]``; ``X | None`` with the default None is a key that may be left out and then means
"not set" (TOML has no null, so a file never gives None). :func:`bounded` metadata adds an allowed range for every
number in the value (each entry of a list) and, for a list, its length; :func:`one_of` lists the allowed values::

    @dataclass(frozen=True)
    class RandomOptions:
        smoothing: float = field(default=0.2, metadata=bounded(0.0, 1.0, lo_open=True))
        seed: int = field(default=0, metadata=bounded(0, 2**32 - 1))

:func:`parse_table` checks a TOML table against such a dataclass and builds it; :func:`check_table` only
checks. Both refuse unknown keys, wrong types, non-finite numbers, wrong lengths and values out of range with
a :class:`ScenarioError` naming the key path (``safety_filter.options.max_acceleration[2]``), what was found
and what is allowed. A new key is one annotated field. A key whose string names a file carries :func:`file_path`
metadata: :func:`resolve_file_paths` takes a relative value from the folder of the file that gives it.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import types
import typing
from pathlib import Path
from typing import Any


class InputError(ValueError):
    """Something a run reads (a scenario, a catalog, a command-line value) is malformed.

    The message is one line: the key or option, what was found and what is allowed. The command line prints
    it and exits with status 2 before anything runs.
    """


class ScenarioError(InputError):
    """A scenario file is malformed; the message names the key and what is allowed."""


def bounded(
    lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False, length: int | None = None
) -> dict:
    """Field metadata: every number of the value lies in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``).

    ``length`` fixes the number of entries of a list-valued field (``tuple[float, ...]``).
    """
    metadata: dict[str, Any] = {"range": (lo, hi, lo_open)}
    if length is not None:
        metadata["length"] = length
    return metadata


def one_of(*choices: Any) -> dict:
    """Field metadata: the value is one of ``choices``."""
    return {"choices": choices}


def file_path() -> dict:
    """Field metadata: the string names a file or folder. A relative one is taken from the folder of the file that
    gives it (:func:`resolve_file_path`), not from the working directory, so that a file means the same wherever
    the command runs; an absolute one is kept."""
    return {"file_path": True}


def resolve_file_path(value: str, folder: Path, key: str) -> str:
    """``value`` of the :func:`file_path` key ``key`` as an absolute path, a relative one taken from ``folder``;
    ScenarioError naming the key, its value and the resolved path when nothing is there. An empty value ("none")
    stays empty."""
    if not value:
        return value
    resolved = os.path.normpath(Path(folder, value).expanduser())
    if not os.path.exists(resolved):
        raise ScenarioError(f"scenario key '{key}' = {value!r}: no file {resolved} (a relative path is taken from "
                            "the scenario file's folder)")
    return resolved


def resolve_file_paths(cls: type, values: typing.Mapping[str, Any], folder: Path, path: str) -> dict[str, Any]:
    """``values`` (a table checked against dataclass ``cls``) with each of ``cls``'s :func:`file_path` fields
    resolved by :func:`resolve_file_path` against ``folder``; ``path`` is the table's key path."""
    paths = {f.name for f in dataclasses.fields(cls) if f.metadata.get("file_path")}
    return {name: resolve_file_path(value, folder, f"{path}.{name}") if name in paths else value
            for name, value in values.items()}


def interval(bounds: tuple[float, float, bool]) -> str:
    """``(0, 1]``-style text of a :func:`bounded` range."""
    lo, hi, lo_open = bounds
    return f"{'(' if lo_open else '['}{_number(lo)}, {_number(hi)}]"


def _number(value: float) -> str:
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


_TYPE_NAMES = {float: "number", int: "integer", bool: "boolean", str: "string", dict: "table"}


def describe(annotation: Any) -> str:
    """The allowed type in words (``a number``, ``a list of 3 numbers``, ``a number or a list of numbers``)."""
    origin = typing.get_origin(annotation)
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        return f"a list of {len(args)} {_plural(args[0])}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(arg) for arg in typing.get_args(annotation) if arg is not type(None))
    name = _TYPE_NAMES.get(annotation, str(annotation))
    return f"{'an' if name[0] in 'aeiou' else 'a'} {name}"


def _plural(annotation: Any) -> str:
    return _TYPE_NAMES.get(annotation, str(annotation)) + "s"


def convert(value: Any, annotation: Any, key: str) -> Any:
    """``value`` as the type ``annotation`` (a list becomes a tuple), or ScenarioError naming ``key``."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        for alternative in typing.get_args(annotation):
            if _is_a(value, alternative):
                return convert(value, alternative, key)
    if not _is_a(value, annotation):
        raise ScenarioError(f"scenario key '{key}' must be {describe(annotation)}, got {value!r}")
    if annotation is float:
        if not math.isfinite(value):
            raise ScenarioError(f"scenario key '{key}' must be a finite number, got {value!r}")
        return float(value)
    if typing.get_origin(annotation) is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(v, args[0], f"{key}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(
                f"scenario key '{key}' must be {describe(annotation)}, got {len(value)} entries: {value!r}"
            )
        return tuple(convert(v, a, f"{key}[{k}]") for k, (v, a) in enumerate(zip(value, args)))
    return value


def _is_a(value: Any, annotation: Any) -> bool:
    """Whether ``value`` is the kind of thing ``annotation`` describes (a list for a tuple, a number...)."""
    origin = typing.get_origin(annotation)
    if origin is tuple:
        return isinstance(value, list)
    if origin in (typing.Union, types.UnionType):
        return False
    if annotation is type(None):
        return value is None
    if annotation in (int, float):
        return isinstance(value, (int, float) if annotation is float else int) and not isinstance(value, bool)
    if annotation in (bool, str, dict):
        return isinstance(value, annotation)
    raise TypeError(f"unsupported scenario annotation {annotation!r}")


def check_bounds(value: Any, metadata: typing.Mapping[str, Any], key: str) -> None:
    """Refuse ``value`` (a converted field value) outside its :func:`bounded` or :func:`one_of` metadata (None, the
    default of an ``X | None`` key left out, has none to break)."""
    if value is None:
        return
    if "choices" in metadata and value not in metadata["choices"]:
        allowed = ", ".join(repr(choice) for choice in metadata["choices"])
        raise ScenarioError(f"scenario key '{key}' = {value!r} is not allowed: allowed {allowed}")
    if "length" in metadata and isinstance(value, tuple) and len(value) != metadata["length"]:
        raise ScenarioError(
            f"scenario key '{key}' = {list(value)} has {len(value)} entries: allowed exactly {metadata['length']}"
        )
    if "range" not in metadata:
        return
    lo, hi, lo_open = metadata["range"]
    entries = enumerate(value) if isinstance(value, tuple) else [(None, value)]
    for index, entry in entries:
        below = entry <= lo if lo_open else entry < lo
        if below or entry > hi:
            where = key if index is None else f"{key}[{index}]"
            raise ScenarioError(
                f"scenario key '{where}' = {entry!r} is out of range: allowed {interval(metadata['range'])}"
            )
    if isinstance(value, tuple) and len(value) == 2 and "length" not in metadata and value[0] > value[1]:
        raise ScenarioError(f"scenario key '{key}' = {list(value)} must have low <= high")


def check_table(
    cls: type, table: Any, path: str, *, bounds: typing.Mapping[str, typing.Mapping[str, Any]] | None = None
) -> dict[str, Any]:
    """The converted values of ``table`` (only the keys it gives), checked against dataclass ``cls``.

    The allowed keys are ``cls``'s init fields, or only the keys of ``bounds`` when given; ``bounds``
    then replaces the fields' own metadata (for a dataclass that is not a scenario table itself).
    """
    if not isinstance(table, dict):
        raise ScenarioError(f"scenario key '{path}' must be a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    allowed = {name: fields[name].metadata for name in fields} if bounds is None else dict(bounds)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ScenarioError(
            f"unknown scenario key '{path}.{unknown[0]}'; allowed in [{path}]: {', '.join(sorted(allowed)) or 'none'}"
        )
    values = {}
    for name, value in table.items():
        key = f"{path}.{name}"
        converted = convert(value, hints[name], key)
        check_bounds(converted, allowed[name], key)
        values[name] = converted
    return values


def parse_table(cls: type, table: Any, path: str) -> Any:
    """An instance of dataclass ``cls`` built from ``table`` after :func:`check_table`."""
    return cls(**check_table(cls, table, path))


#: the deepest nesting of arrays and tables a document may hold: the deepest real file nests 4 levels (an inline
#: object's pieces' positions); a parser recursing over thousands of levels exhausts Python's stack
MAX_NESTING = 32
#: TOML's integers are 64-bit signed ("an integer that cannot be represented losslessly must be an error", TOML
#: 1.0.0): a larger one would overflow when used as a float or given to numpy
INT64_RANGE = (-(2**63), 2**63 - 1)


def check_document(document: Any, error: type[Exception], where: str) -> None:
    """Refuse what a parsed TOML document (or one ``--set`` value) may hold that no run can use, raising ``error``
    with a message starting with ``where``: nesting deeper than :data:`MAX_NESTING`, an integer outside
    :data:`INT64_RANGE`, a string with a NUL byte (no file name or path can hold one). Walks without recursion,
    so that it is safe on any depth."""
    pending = [(document, 0)]
    while pending:
        value, depth = pending.pop()
        if isinstance(value, (dict, list)):
            if depth >= MAX_NESTING:
                raise error(f"{where}: arrays and tables nested deeper than {MAX_NESTING} levels: allowed at most "
                            f"{MAX_NESTING}")
            children = value.values() if isinstance(value, dict) else value
            keys = value.keys() if isinstance(value, dict) else ()
            pending.extend((child, depth + 1) for child in children)
            pending.extend((key, depth + 1) for key in keys)
        elif isinstance(value, int) and not isinstance(value, bool):
            if not INT64_RANGE[0] <= value <= INT64_RANGE[1]:
                raise error(f"{where}: an integer of {len(str(abs(value)))} digits is out of range: allowed "
                            f"[-2**63, 2**63 - 1] (TOML's 64-bit integers)")
        elif isinstance(value, str) and "\0" in value:
            raise error(f"{where}: the string {value[:40]!r} holds a NUL byte: allowed text without one")


#: the longest name (an object's, a scenario's, an experiment's) a file may give: names head table columns and
#: folder names; 64 characters is four times the longest shipped one
MAX_NAME_LENGTH = 64


def check_name(value: str, key: str, error: type[Exception]) -> None:
    """Refuse a name that is empty, longer than :data:`MAX_NAME_LENGTH` or not printable (a NUL, a newline or a
    terminal escape sequence would be printed raw into every table and message that names it)."""
    if not value.strip() or len(value) > MAX_NAME_LENGTH or not value.isprintable():
        raise error(f"{key} = {value!r}: allowed a non-empty printable name of at most {MAX_NAME_LENGTH} "
                    "characters (no control characters or terminal escapes)")


def read_toml(path: str | Path, error: type[Exception], kind: str) -> dict:
    """The TOML document in ``path``, checked by :func:`check_document`; every way the file can be unusable is one
    ``error`` naming the file: missing (``'<kind> file ... does not exist'``), not a regular file, unreadable,
    not UTF-8, not valid TOML or nested beyond what the parser's recursion survives
    (``'<path>: not valid TOML: ...'``)."""
    path = Path(path)
    if not path.exists():
        raise error(f"{kind} file {path} does not exist")
    if not path.is_file():
        raise error(f"{kind} file {path} is not a regular file (a directory?): allowed a TOML file")
    try:
        with open(path, "rb") as handle:
            document = tomllib.load(handle)
    except OSError as problem:
        raise error(f"{kind} file {path}: cannot read it: {problem.strerror or problem}") from problem
    except UnicodeDecodeError as problem:
        raise error(f"{path}: not valid TOML: not UTF-8 text (byte {problem.object[problem.start]:#04x} at "
                    f"offset {problem.start}): allowed UTF-8") from problem
    except RecursionError as problem:
        raise error(f"{path}: not valid TOML: arrays or tables nested too deep to parse: allowed at most "
                    f"{MAX_NESTING} levels") from problem
    except tomllib.TOMLDecodeError as problem:
        raise error(f"{path}: not valid TOML: {problem}") from problem
    check_document(document, error, str(path))
    return document
